# Another C++ project using an installed STAR core:
#   cmake -S . -B build -DCMAKE_INSTALL_PREFIX=/opt/star && cmake --build build
#   cmake --install build                          # (in STAR's checkout)
#   cmake -S cpp/examples/find_package -B consumer -DCMAKE_PREFIX_PATH=/opt/star
cmake_minimum_required(VERSION 3.18)
project(star_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(star 0.1 REQUIRED)
add_executable(star_consumer main.cpp)
target_link_libraries(star_consumer PRIVATE star::core)
