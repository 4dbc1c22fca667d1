// Which vector kernels run, chosen when the program runs.
//
// The default build targets the compiler's baseline (SSE2 on x86-64) so that a
// wheel runs on any x86-64 CPU. The kernels of star/int16_kernels.hpp and
// star/fp32_kernels.hpp are compiled once per instruction set, each inside its
// own target region (STAR_TARGET_BEGIN / STAR_TARGET_END: GCC's
// `#pragma GCC target`, clang's `#pragma clang attribute`), so one build
// carries all of them and nothing outside those regions uses more than the
// baseline:
//
//   scalar      the portable code (SSE2 on x86-64, plain C++ elsewhere)
//   avx2        AVX2 + FMA: 8-sample int16 blocks (vpmaddwd + vpaddd),
//               16-sample fp32 blocks
//   avxvnni     the avx2 kernels with AVX-VNNI's vpdpwssd (VEX, 256 bits)
//   avx512      AVX-512 F/BW/DQ/VL: 16-sample int16 blocks (vpmaddwd +
//               vpaddd on zmm), 32-sample fp32 blocks
//   avx512vnni  the avx512 kernels with AVX-512 VNNI's vpdpwssd (zmm)
//   neon        AArch64: 8-sample int16 blocks (smlal by lane, the tanh with
//               tbl and sqrdmulh); fp32 as scalar (Eigen's NEON code)
//
// active_kernel() is the one that runs: at first use the best one this CPU
// supports (CPUID, and XGETBV for the operating system's support of the ymm
// and zmm state), or the one the environment variable STAR_KERNEL names
// (kernel_env_error() says when that is unknown or unsupported; the Python
// module refuses to import then). set_kernel() changes it (tests, benchmarks).
// Every kernel computes the same results as the portable code: int16 bit for
// bit, fp32 to within the tolerance its tests state.
#pragma once

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <type_traits>

#if !defined(STAR_NO_SIMD) && defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <cpuid.h>
// GCC 12 reports (maybe-)uninitialized inside its own AVX-512 headers (the
// self-initialised `_mm512_undefined_*` of GCC bug 105593, false positives in
// the compiler's header, not STAR's code); the warnings take the location in
// the header, so they are switched off for its text alone.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include <immintrin.h>
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
#define STAR_HAVE_AVX2_KERNELS 1
#define STAR_HAVE_X86_KERNELS 1
#define STAR_PRAGMA_(x) _Pragma(#x)
#if defined(__clang__)
#define STAR_TARGET_BEGIN(T) \
  STAR_PRAGMA_(clang attribute push(__attribute__((target(T))), apply_to = function))
#define STAR_TARGET_END _Pragma("clang attribute pop")
#else
#define STAR_TARGET_BEGIN(T) _Pragma("GCC push_options") STAR_PRAGMA_(GCC target(T))
#define STAR_TARGET_END _Pragma("GCC pop_options")
#endif
// The instruction sets of each kernel (the target strings of its region).
#define STAR_TARGET_AVX2 "avx2,fma"
#define STAR_TARGET_AVXVNNI "avx2,fma,avxvnni"
#define STAR_TARGET_AVX512 "avx2,fma,avx512f,avx512bw,avx512dq,avx512vl"
#define STAR_TARGET_AVX512VNNI "avx2,fma,avx512f,avx512bw,avx512dq,avx512vl,avx512vnni"
#if defined(__AVX2__) && defined(__FMA__)
#define STAR_AVX2_BASELINE 1
#endif
#define STAR_AVX2_BEGIN STAR_TARGET_BEGIN(STAR_TARGET_AVX2)
#define STAR_AVX2_END STAR_TARGET_END
#endif

// AArch64: NEON is part of the architecture, so its kernels need no run-time check.
#if !defined(STAR_NO_SIMD) && defined(__aarch64__) && defined(__ARM_NEON)
#include <arm_neon.h>
#define STAR_HAVE_NEON_KERNELS 1
#endif

// Full unrolling of the loops over a kernel's register-held accumulators
// (a compile-time count): without it GCC 12 keeps such arrays in memory and
// stores every accumulator on every step.
#define STAR_UNROLL _Pragma("GCC unroll 16")

namespace star {

// The kernel variants, in the order of preference (a later one is faster
// where the CPU runs it).
enum class Kernel : int {
  scalar = 0,
  avx2 = 1,
  avxvnni = 2,
  avx512 = 3,
  avx512vnni = 4,
  neon = 5,
};
inline constexpr int kNumKernels = 6;

inline const char* kernel_name(Kernel k) noexcept {
  switch (k) {
    case Kernel::scalar:
      return "scalar";
    case Kernel::avx2:
      return "avx2";
    case Kernel::avxvnni:
      return "avxvnni";
    case Kernel::avx512:
      return "avx512";
    case Kernel::avx512vnni:
      return "avx512vnni";
    case Kernel::neon:
      return "neon";
  }
  return "unknown";
}

// The kernel of that name, or false.
inline bool parse_kernel(const char* name, Kernel* k) noexcept {
  for (int i = 0; i < kNumKernels; ++i) {
    if (std::strcmp(name, kernel_name(static_cast<Kernel>(i))) == 0) {
      *k = static_cast<Kernel>(i);
      return true;
    }
  }
  return false;
}

// What this CPU (and its operating system) runs.
struct CpuFeatures {
  bool avx2 = false, fma = false, avxvnni = false;
  bool avx512f = false, avx512bw = false, avx512dq = false, avx512vl = false, avx512vnni = false;
  bool os_ymm = false, os_zmm = false;  // XCR0: the OS saves the ymm / zmm state
};

inline CpuFeatures detect_cpu_features() noexcept {
  CpuFeatures f;
#if defined(STAR_HAVE_X86_KERNELS)
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (!__get_cpuid(1, &a, &b, &c, &d)) return f;
  const bool osxsave = (c >> 27) & 1u;
  f.fma = (c >> 12) & 1u;
  if (osxsave) {
    unsigned lo = 0, hi = 0;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    f.os_ymm = (lo & 0x6u) == 0x6u;    // SSE and AVX state
    f.os_zmm = (lo & 0xE6u) == 0xE6u;  // and opmask, ZMM_Hi256, Hi16_ZMM
  }
  if (__get_cpuid_max(0, nullptr) >= 7) {
    __cpuid_count(7, 0, a, b, c, d);
    f.avx2 = (b >> 5) & 1u;
    f.avx512f = (b >> 16) & 1u;
    f.avx512dq = (b >> 17) & 1u;
    f.avx512bw = (b >> 30) & 1u;
    f.avx512vl = (b >> 31) & 1u;
    f.avx512vnni = (c >> 11) & 1u;
    __cpuid_count(7, 1, a, b, c, d);
    f.avxvnni = (a >> 4) & 1u;
  }
#endif
  return f;
}

inline const CpuFeatures& cpu_features() noexcept {
  static const CpuFeatures f = detect_cpu_features();
  return f;
}

// Whether this build carries kernel k and this CPU runs it.
inline bool kernel_supported(Kernel k) noexcept {
  if (k == Kernel::scalar) return true;
#if defined(STAR_HAVE_NEON_KERNELS)
  if (k == Kernel::neon) return true;
#endif
#if defined(STAR_HAVE_X86_KERNELS)
  const CpuFeatures& f = cpu_features();
  const bool avx2 = f.os_ymm && f.avx2 && f.fma;
  const bool avx512 = avx2 && f.os_zmm && f.avx512f && f.avx512bw && f.avx512dq && f.avx512vl;
  switch (k) {
    case Kernel::avx2:
      return avx2;
    case Kernel::avxvnni:
      return avx2 && f.avxvnni;
    case Kernel::avx512:
      return avx512;
    case Kernel::avx512vnni:
      return avx512 && f.avx512vnni;
    default:
      return false;
  }
#else
  return false;
#endif
}

// The fastest kernel this CPU runs.
inline Kernel best_kernel() noexcept {
  for (int i = kNumKernels - 1; i > 0; --i) {
    if (kernel_supported(static_cast<Kernel>(i))) return static_cast<Kernel>(i);
  }
  return Kernel::scalar;
}

// "scalar, avx2, ..." (those this CPU runs, or all).
inline std::string kernel_list(bool supported_only) {
  std::string s;
  for (int i = 0; i < kNumKernels; ++i) {
    const auto k = static_cast<Kernel>(i);
    if (supported_only && !kernel_supported(k)) continue;
    if (!s.empty()) s += ", ";
    s += kernel_name(k);
  }
  return s;
}

namespace detail {

struct KernelState {
  std::atomic<int> active{0};
  std::string env_error;  // set once, at initialisation
  KernelState() {
    Kernel k = best_kernel();
    const char* env = std::getenv("STAR_KERNEL");
    if (env != nullptr && *env != '\0') {
      Kernel want = Kernel::scalar;
      if (!parse_kernel(env, &want)) {
        env_error = std::string("STAR_KERNEL=") + env + " is not a kernel; the kernels are " +
                    kernel_list(false) + " (this CPU runs " + kernel_list(true) + ")";
      } else if (!kernel_supported(want)) {
        env_error = std::string("STAR_KERNEL=") + env + ": this CPU does not run it; it runs " +
                    kernel_list(true);
      } else {
        k = want;
      }
    }
    active.store(static_cast<int>(k), std::memory_order_relaxed);
  }
};

inline KernelState& kernel_state() {
  static KernelState s;
  return s;
}

}  // namespace detail

// The kernel that runs now.
inline Kernel active_kernel() noexcept {
  return static_cast<Kernel>(detail::kernel_state().active.load(std::memory_order_relaxed));
}

// Why STAR_KERNEL was not followed (empty when it was, or is unset); the best
// kernel runs then.
inline const std::string& kernel_env_error() noexcept { return detail::kernel_state().env_error; }

// Run kernel k from now on; false (nothing changed) where this CPU does not
// run it. Not meant to race with running forward calls (tests, benchmarks).
inline bool set_kernel(Kernel k) noexcept {
  if (!kernel_supported(k)) return false;
  detail::kernel_state().active.store(static_cast<int>(k), std::memory_order_relaxed);
  return true;
}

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

}  // namespace detail

// True where this CPU runs AVX2 and FMA (checked once).
inline bool cpu_has_avx2() noexcept { return kernel_supported(Kernel::avx2); }

// Whether an x86 vector kernel runs now: they all include AVX2.
inline bool use_avx2() noexcept {
  const Kernel k = active_kernel();
  return k != Kernel::scalar && k != Kernel::neon;
}

// Whether the 512-bit kernels run now.
inline bool use_avx512() noexcept {
  const Kernel k = active_kernel();
  return k == Kernel::avx512 || k == Kernel::avx512vnni;
}

// Allow (the best kernel) or forbid (scalar) the vector kernels; returns
// whether they ran before. For tests and benchmarks that compare them with the
// portable code.
inline bool set_avx2_allowed(bool allowed) noexcept {
  const bool was = use_avx2();
  set_kernel(allowed ? best_kernel() : Kernel::scalar);
  return was;
}

}  // namespace star
