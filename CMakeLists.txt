cmake_minimum_required(VERSION 3.18)
# VERSION matches pyproject.toml (tests/test_release.py pins the two together).
project(star VERSION 0.1.0 LANGUAGES C CXX)
include(GNUInstallDirs)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

# A pip build (SKBUILD defined) makes the extension only; a plain CMake build
# makes the C++ tests and the example program.
if(SKBUILD)
  set(_star_pip_build ON)
else()
  set(_star_pip_build OFF)
endif()
option(STAR_BUILD_PYTHON "Build the star._core Python extension" ${_star_pip_build})
if(_star_pip_build)
  set(_star_tests_default OFF)
else()
  set(_star_tests_default ON)
endif()
option(STAR_BUILD_TESTS "Build the C++ test binary and example program" ${_star_tests_default})
option(STAR_SANITIZE "Build with -fsanitize=address,undefined" OFF)

find_package(Python COMPONENTS Interpreter Development.Module)

# Eigen comes from PyPI (cmeel-eigen ships its headers and CMake config under
# <site-packages>/cmeel.prefix), so no system install is needed. A system
# Eigen3 is used when no such prefix is found.
if(Python_Interpreter_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import sys, pathlib; print(';'.join(str(pathlib.Path(p) / 'cmeel.prefix') for p in sys.path if (pathlib.Path(p) / 'cmeel.prefix').is_dir()))"
    OUTPUT_VARIABLE STAR_CMEEL_PREFIXES OUTPUT_STRIP_TRAILING_WHITESPACE)
  list(APPEND CMAKE_PREFIX_PATH ${STAR_CMEEL_PREFIXES})
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# The default build is portable (the compiler's baseline, SSE2 on x86-64), so a wheel
# built on one machine runs on any other: the kernels of each instruction set (AVX2,
# AVX-VNNI, AVX-512, AVX-512 VNNI) are compiled in their own target regions of the
# headers (cpp/include/star/simd.hpp) and chosen at run time by CPUID. STAR_NATIVE=ON
# (pip install . -C cmake.define.STAR_NATIVE=ON) compiles the rest for this machine's
# CPU too. Results are bit-identical either way, only speed differs (README, "The
# accelerator core"; docs/results.md, "Kernels").
option(STAR_NATIVE "Compile for this machine's CPU (-march=native)" OFF)
if(STAR_NATIVE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag("-march=native" STAR_HAS_MARCH_NATIVE)
  if(STAR_HAS_MARCH_NATIVE)
    add_compile_options($<$<COMPILE_LANGUAGE:CXX>:-march=native>)
  endif()
endif()

if(STAR_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# Header-only core: everything the Python module, the tests and an embedded
# host program need lives in cpp/include/star/.
add_library(star_core INTERFACE)
add_library(star::core ALIAS star_core)
target_include_directories(star_core INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(star_core INTERFACE Eigen3::Eigen)

# A plain CMake build installs the headers as a package: another C++ project then
# uses find_package(star) and links star::core (cpp/examples/find_package/).
if(NOT SKBUILD)
  include(CMakePackageConfigHelpers)
  set_target_properties(star_core PROPERTIES EXPORT_NAME core)
  install(TARGETS star_core EXPORT starTargets)
  install(DIRECTORY cpp/include/star DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  set(_star_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/star)
  install(EXPORT starTargets NAMESPACE star:: DESTINATION ${_star_cmake_dir})
  configure_package_config_file(cmake/starConfig.cmake.in
    ${PROJECT_BINARY_DIR}/starConfig.cmake INSTALL_DESTINATION ${_star_cmake_dir})
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/starConfigVersion.cmake
    VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES ${PROJECT_BINARY_DIR}/starConfig.cmake
    ${PROJECT_BINARY_DIR}/starConfigVersion.cmake DESTINATION ${_star_cmake_dir})
endif()

if(STAR_BUILD_PYTHON)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE cpp/bindings/star_core.cpp)
  find_package(Threads REQUIRED)  # star/parallel.hpp: forward(x, threads=)
  target_link_libraries(_core PRIVATE star_core Threads::Threads)
  install(TARGETS _core DESTINATION star)
  # The C engine `star export` completes with a network's data (python/star/hardware/export.py
  # reads star/embedded/, or cpp/embedded/ in an editable install).
  install(FILES cpp/embedded/star_engine.c DESTINATION star/embedded)
  # The C example `star example c` writes out (python/star/cli/example.py reads
  # star/examples/, or cpp/examples/ in an editable install).
  install(FILES cpp/examples/pool_example.c DESTINATION star/examples)
  # star/models holds only what models/MANIFEST names (release artefacts), never a
  # whole folder: logs, checkpoints and a maintainer's local pools stay out.
  set(_models ${PROJECT_SOURCE_DIR}/models)
  file(STRINGS ${_models}/MANIFEST _manifest REGEX "^[^#]")
  foreach(_line IN LISTS _manifest)
    if(_line MATCHES "^pool (.+)$")
      set(_d pools/${CMAKE_MATCH_1})
      if(NOT EXISTS ${_models}/${_d}/pool.json AND NOT EXISTS ${_models}/${_d}/search.json)
        message(FATAL_ERROR "models/MANIFEST names ${_d}, which holds no pool")
      endif()
      set(_globs ${_d}/pool.json ${_d}/search.json ${_d}/MODEL.md
                 ${_d}/partition_[0-9][0-9][0-9][0-9].npz
                 ${_d}/partition_[0-9][0-9][0-9][0-9].b.npz
                 ${_d}/partition_[0-9][0-9][0-9][0-9].inner.npz
                 ${_d}/partition_[0-9][0-9][0-9][0-9].inner.b.npz)
    else()
      set(_globs ${_line})
    endif()
    foreach(_g IN LISTS _globs)
      file(GLOB _files RELATIVE ${_models} ${_models}/${_g})
      foreach(_f IN LISTS _files)
        get_filename_component(_sub ${_f} DIRECTORY)
        install(FILES ${_models}/${_f} DESTINATION star/models/${_sub})
      endforeach()
    endforeach()
  endforeach()
endif()

# Warnings on this project's own C++ (tests, example; the headers they include), as
# errors with STAR_WERROR=ON (CI). Eigen and pybind11 are not ours: not covered.
option(STAR_WERROR "Treat warnings in STAR's C++ tests and example as errors" OFF)
set(STAR_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion)
if(STAR_WERROR)
  list(APPEND STAR_WARNINGS -Werror)
endif()

if(STAR_BUILD_TESTS)
  enable_testing()
  add_executable(star_selector_tests cpp/tests/test_selector.cpp)
  target_compile_options(star_selector_tests PRIVATE ${STAR_WARNINGS})
  target_link_libraries(star_selector_tests PRIVATE star_core)
  add_test(NAME star_selector_tests COMMAND star_selector_tests)

  # The accelerator core, with every kernel this CPU runs (star_core_tests sets each
  # in turn) and built without any (STAR_NO_SIMD); all must give the reference results.
  add_executable(star_core_tests cpp/tests/test_core.cpp)
  target_compile_options(star_core_tests PRIVATE ${STAR_WARNINGS})
  target_link_libraries(star_core_tests PRIVATE star_core)
  add_test(NAME star_core_tests COMMAND star_core_tests)
  add_executable(star_core_tests_scalar cpp/tests/test_core.cpp)
  target_compile_options(star_core_tests_scalar PRIVATE ${STAR_WARNINGS})
  target_link_libraries(star_core_tests_scalar PRIVATE star_core)
  target_compile_definitions(star_core_tests_scalar PRIVATE STAR_NO_SIMD)
  add_test(NAME star_core_tests_scalar COMMAND star_core_tests_scalar)
  # The same compiled for this machine's CPU (-march=native), whatever STAR_NATIVE
  # says, so a native build's code is tested too.
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag("-march=native" STAR_TESTS_MARCH_NATIVE)
  if(STAR_TESTS_MARCH_NATIVE AND NOT STAR_NATIVE)
    add_executable(star_core_tests_native cpp/tests/test_core.cpp)
    target_compile_options(star_core_tests_native PRIVATE ${STAR_WARNINGS})
    target_link_libraries(star_core_tests_native PRIVATE star_core)
    # GCC 12 reports (maybe-)uninitialized inside its own avx512fintrin.h, the latter
    # under the sanitizers (false positives in the compiler's header, not STAR's code)
    target_compile_options(star_core_tests_native PRIVATE -march=native
      -Wno-maybe-uninitialized -Wno-uninitialized)
    add_test(NAME star_core_tests_native COMMAND star_core_tests_native)
  endif()

  # A plain C++ program on the public headers: runs a network on the emulated
  # accelerator and prints its report.
  add_executable(star_accelerator_example cpp/examples/accelerator_example.cpp)
  target_compile_options(star_accelerator_example PRIVATE ${STAR_WARNINGS})
  target_link_libraries(star_accelerator_example PRIVATE star_core)
  add_test(NAME star_accelerator_example COMMAND star_accelerator_example 16)
endif()
