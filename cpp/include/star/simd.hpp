// Which vector kernels run, chosen when the program runs.
//
// The default build targets the compiler's baseline (SSE2 on x86-64) so that a
// wheel runs on any x86-64 CPU. The batched kernels (star/int16_kernels.hpp,
// star/fp32_kernels.hpp) are compiled a second time for AVX2 + FMA inside
// STAR_AVX2_BEGIN / STAR_AVX2_END, and run where the CPU has them
// (use_avx2()). A build for a CPU with AVX2 (STAR_NATIVE=ON) compiles them
// normally. Every kernel computes the same results as the portable code: int16
// bit for bit, fp32 to within the tolerance its tests state.
#pragma once

#include <atomic>
#include <type_traits>

#if !defined(STAR_NO_SIMD) && defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define STAR_HAVE_AVX2_KERNELS 1
#if defined(__AVX2__) && defined(__FMA__)
#define STAR_AVX2_BASELINE 1
#define STAR_AVX2_BEGIN
#define STAR_AVX2_END
#elif defined(__clang__)
#define STAR_AVX2_BEGIN \
  _Pragma("clang attribute push(__attribute__((target(\"avx2,fma\"))), apply_to = function)")
#define STAR_AVX2_END _Pragma("clang attribute pop")
#else
#define STAR_AVX2_BEGIN _Pragma("GCC push_options") _Pragma("GCC target(\"avx2,fma\")")
#define STAR_AVX2_END _Pragma("GCC pop_options")
#endif
#endif

// Full unrolling of the loops over a kernel's register-held accumulators
// (a compile-time count): without it GCC 12 keeps such arrays in memory and
// stores every accumulator on every step.
#define STAR_UNROLL _Pragma("GCC unroll 16")

namespace star {

namespace detail {

// Calls gemv(G, g) over a layer's ng groups of 8 rows, 4 groups at a time and
// the tail through a switch (G a std::integral_constant: the kernels' register
// arrays need a compile-time count). Shared by the int16 and fp32 one-sample
// kernels.
template <class Gemv>
inline void for_row_groups(int ng, Gemv&& gemv) noexcept {
  int g = 0;
  for (; g + 4 <= ng; g += 4) gemv(std::integral_constant<int, 4>{}, g);
  switch (ng - g) {
    case 3:
      gemv(std::integral_constant<int, 3>{}, g);
      break;
    case 2:
      gemv(std::integral_constant<int, 2>{}, g);
      break;
    case 1:
      gemv(std::integral_constant<int, 1>{}, g);
      break;
    default:
      break;
  }
}

// Tests switch the AVX2 kernels off to compare them with the portable code.
inline std::atomic<bool>& avx2_allowed() noexcept {
  static std::atomic<bool> allowed{true};
  return allowed;
}
}  // namespace detail

// True where this CPU runs AVX2 and FMA (checked once).
inline bool cpu_has_avx2() noexcept {
#if defined(STAR_AVX2_BASELINE)
  return true;
#elif defined(STAR_HAVE_AVX2_KERNELS)
  static const bool has = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
#else
  return false;
#endif
}

// Whether the batched AVX2 kernels run now.
inline bool use_avx2() noexcept {
  return cpu_has_avx2() && detail::avx2_allowed().load(std::memory_order_relaxed);
}

// Allow (the default) or forbid the AVX2 kernels; returns the previous setting.
// For tests and benchmarks that compare them with the portable code.
inline bool set_avx2_allowed(bool allowed) noexcept {
  return detail::avx2_allowed().exchange(allowed, std::memory_order_relaxed);
}

}  // namespace star
