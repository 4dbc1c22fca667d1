// Kernels of the int16 network (used by star/mlp.hpp). Every kernel computes
// the same exact integer sums as the plain reference loop dot_i16_scalar, so
// which one runs never changes a result; the C++ tests compare them.
//
// Exactness of the SIMD kernels. The activation x is split into bytes,
// x = 256 * hi + lo with lo in [0, 255] and hi in [-128, 127]. A pair product
// w0 lo0 + w1 lo1 (one pmaddwd / vpdpwssd lane step) then has magnitude at
// most 2 * 32767 * 255 < 2^24, and w0 hi0 + w1 hi1 at most 2 * 32767 * 128 =
// 2^23 - 2^8, so an int32 lane can take kChunkSteps = 127 such steps without
// overflow. After each chunk the lanes are widened to int64 and combined as
// sum_lo + 256 * sum_hi. (Weights never hold -32768; see fixed_point.hpp.)
//
// Weights are stored once, in groups of 8 output rows with feature pairs
// interleaved (PackedWeights), which serves both kernels:
//   gemv_groups   one sample: 8 outputs per int32 lane vector, the input
//                 pair (x[2j], x[2j+1]) broadcast; no horizontal sums (the
//                 single-sample path).
//   layer_block   8 or 16 samples, one per int32 lane: the input stored
//                 pair-interleaved, each weight pair broadcast (the batched
//                 path; needs AVX2). Weights are read once per block.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#if !defined(STAR_NO_SIMD) && defined(__AVX2__)
#include <immintrin.h>
#define STAR_SIMD_AVX2 1
#if defined(__AVX512VNNI__) && defined(__AVX512VL__)
#define STAR_SIMD_VNNI 1
#endif
#elif !defined(STAR_NO_SIMD) && defined(__SSE2__)
#include <emmintrin.h>
#define STAR_SIMD_SSE2 1
#endif

#include "star/fixed_point.hpp"
#include "star/tanh_lut.hpp"

namespace star {

// Which int16 kernel this build uses.
inline const char* simd_kernel_name() noexcept {
#if defined(STAR_SIMD_VNNI)
  return "avx2+avx512vnni";
#elif defined(STAR_SIMD_AVX2)
  return "avx2";
#elif defined(STAR_SIMD_SSE2)
  return "sse2";
#else
  return "scalar";
#endif
}

namespace detail {

// Lane steps an int32 accumulator of split products can take (see above).
inline constexpr int kChunkSteps = 127;

// The reference: exact sum_i w[i] x[i] in int64, any n.
inline std::int64_t dot_i16_scalar(const std::int16_t* w, const std::int16_t* x, int n) noexcept {
  std::int64_t acc = 0;
  for (int i = 0; i < n; ++i)
    acc += static_cast<std::int32_t>(w[i]) * static_cast<std::int32_t>(x[i]);
  return acc;
}

// x = 256 * hi + lo, lo in [0, 255], hi in [-128, 127].
inline void split_bytes(const std::int16_t* x, int n, std::int16_t* lo, std::int16_t* hi) noexcept {
  for (int i = 0; i < n; ++i) {
    lo[i] = static_cast<std::int16_t>(x[i] & 0xFF);
    hi[i] = static_cast<std::int16_t>(x[i] >> 8);
  }
}

#if defined(STAR_SIMD_AVX2)
inline __m256i dp_i16(__m256i acc, __m256i a, __m256i b) noexcept {
#if defined(STAR_SIMD_VNNI)
  return _mm256_dpwssd_epi32(acc, a, b);
#else
  return _mm256_add_epi32(acc, _mm256_madd_epi16(a, b));
#endif
}
// Exact sum of the 8 int32 lanes, in int64.
inline std::int64_t hsum_i32(__m256i v) noexcept {
  const __m256i w = _mm256_add_epi64(_mm256_cvtepi32_epi64(_mm256_castsi256_si128(v)),
                                     _mm256_cvtepi32_epi64(_mm256_extracti128_si256(v, 1)));
  const __m128i t = _mm_add_epi64(_mm256_castsi256_si128(w), _mm256_extracti128_si256(w, 1));
  return _mm_cvtsi128_si64(t) + _mm_extract_epi64(t, 1);
}
inline __m256i load256(const std::int16_t* p) noexcept {
  return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
}
#elif defined(STAR_SIMD_SSE2)
inline std::int64_t hsum_i32(__m128i v) noexcept {
  const __m128i sign = _mm_srai_epi32(v, 31);
  const __m128i w = _mm_add_epi64(_mm_unpacklo_epi32(v, sign), _mm_unpackhi_epi32(v, sign));
  alignas(16) std::int64_t t[2];
  _mm_store_si128(reinterpret_cast<__m128i*>(t), w);
  return t[0] + t[1];
}
inline __m128i load128(const std::int16_t* p) noexcept {
  return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
}
#endif

inline int num_pairs(int n) noexcept { return (n + 1) / 2; }
inline int num_groups(int n) noexcept { return (n + 7) / 8; }

// W (out x in, row-major) rearranged as
//   w[(g * np + j) * 16 + 2 l + t] = W[8 g + l][2 j + t]   (zero outside W)
// for np = ceil(in / 2) feature pairs and ng = ceil(out / 8) row groups.
struct PackedWeights {
  int in = 0, out = 0, np = 0, ng = 0;
  std::vector<std::int16_t> w;

  PackedWeights() = default;
  PackedWeights(const std::int16_t* W, int in_, int out_)
      : in(in_),
        out(out_),
        np(num_pairs(in_)),
        ng(num_groups(out_)),
        w(std::size_t(np) * std::size_t(ng) * 16, 0) {
    for (int o = 0; o < out; ++o) {
      for (int i = 0; i < in; ++i)
        w[index(o, i)] = W[std::size_t(o) * std::size_t(in) + std::size_t(i)];
    }
  }
  std::size_t index(int o, int i) const noexcept {
    return (std::size_t(o / 8) * std::size_t(np) + std::size_t(i / 2)) * 16 +
           std::size_t(2 * (o % 8) + (i % 2));
  }
  std::int16_t at(int o, int i) const noexcept { return w[index(o, i)]; }
  const std::int16_t* data() const noexcept { return w.data(); }
};

inline std::int32_t load_pair(const std::int16_t* p) noexcept {
  std::int32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// acc[8 (g0 + k) + l] = sum_i W[8 (g0 + k) + l][i] x[i] for k < G row groups.
// x holds 2 np elements (an odd tail lane meets a zero weight); xl / xh are
// split_bytes(x). The scalar build reads x, the SIMD builds xl / xh.
template <int G>
inline void gemv_groups(const PackedWeights& P, int g0, const std::int16_t* x,
                        const std::int16_t* xl, const std::int16_t* xh,
                        std::int64_t* acc) noexcept {
  const int np = P.np;
#if defined(STAR_SIMD_AVX2)
  (void)x;
  for (int c0 = 0; c0 < np; c0 += kChunkSteps) {
    const int c1 = std::min(np, c0 + kChunkSteps);
    __m256i L[G], H[G];
    for (int k = 0; k < G; ++k) L[k] = H[k] = _mm256_setzero_si256();
    for (int j = c0; j < c1; ++j) {
      const __m256i a = _mm256_set1_epi32(load_pair(xl + 2 * j));
      const __m256i b = _mm256_set1_epi32(load_pair(xh + 2 * j));
      for (int k = 0; k < G; ++k) {
        const __m256i v =
            load256(P.data() + (std::size_t(g0 + k) * std::size_t(np) + std::size_t(j)) * 16);
        L[k] = dp_i16(L[k], v, a);
        H[k] = dp_i16(H[k], v, b);
      }
    }
    for (int k = 0; k < G; ++k) {
      const __m256i l0 = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(L[k]));
      const __m256i l1 = _mm256_cvtepi32_epi64(_mm256_extracti128_si256(L[k], 1));
      const __m256i h0 = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(H[k]));
      const __m256i h1 = _mm256_cvtepi32_epi64(_mm256_extracti128_si256(H[k], 1));
      __m256i s0 = _mm256_add_epi64(l0, _mm256_slli_epi64(h0, 8));
      __m256i s1 = _mm256_add_epi64(l1, _mm256_slli_epi64(h1, 8));
      auto* dst = reinterpret_cast<__m256i*>(acc + 8 * (g0 + k));
      if (c0 > 0) {
        s0 = _mm256_add_epi64(s0, _mm256_loadu_si256(dst));
        s1 = _mm256_add_epi64(s1, _mm256_loadu_si256(dst + 1));
      }
      _mm256_storeu_si256(dst, s0);
      _mm256_storeu_si256(dst + 1, s1);
    }
  }
#elif defined(STAR_SIMD_SSE2)
  (void)x;
  for (int c0 = 0; c0 < np; c0 += kChunkSteps) {
    const int c1 = std::min(np, c0 + kChunkSteps);
    __m128i L[2 * G], H[2 * G];
    for (int k = 0; k < 2 * G; ++k) L[k] = H[k] = _mm_setzero_si128();
    for (int j = c0; j < c1; ++j) {
      const __m128i a = _mm_set1_epi32(load_pair(xl + 2 * j));
      const __m128i b = _mm_set1_epi32(load_pair(xh + 2 * j));
      for (int k = 0; k < 2 * G; ++k) {
        const __m128i v =
            load128(P.data() + (std::size_t(g0 + k / 2) * std::size_t(np) + std::size_t(j)) * 16 +
                    8 * (k % 2));
        L[k] = _mm_add_epi32(L[k], _mm_madd_epi16(v, a));
        H[k] = _mm_add_epi32(H[k], _mm_madd_epi16(v, b));
      }
    }
    for (int k = 0; k < 2 * G; ++k) {
      alignas(16) std::int32_t l32[4], h32[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(l32), L[k]);
      _mm_store_si128(reinterpret_cast<__m128i*>(h32), H[k]);
      std::int64_t* dst = acc + 8 * g0 + 4 * k;
      for (int q = 0; q < 4; ++q) {
        const std::int64_t v = std::int64_t(l32[q]) + 256 * std::int64_t(h32[q]);
        dst[q] = (c0 > 0 ? dst[q] : 0) + v;
      }
    }
  }
#else
  (void)xl;
  (void)xh;
  for (int k = 0; k < G; ++k) {
    std::int64_t a[8] = {};
    const std::int16_t* wg = P.data() + std::size_t(g0 + k) * std::size_t(np) * 16;
    for (int j = 0; j < np; ++j) {
      const std::int32_t x0 = x[2 * j], x1 = x[2 * j + 1];
      for (int l = 0; l < 8; ++l)
        a[l] += std::int32_t(wg[16 * j + 2 * l]) * x0 + std::int32_t(wg[16 * j + 2 * l + 1]) * x1;
    }
    for (int l = 0; l < 8; ++l) acc[8 * (g0 + k) + l] = a[l];
  }
#endif
}

// q[i] = quantize_input(x[i], frac) for i < n; false if any x[i] is NaN or
// inf (q is then unspecified). The vector path does the same double
// arithmetic as quantize_input, lane by lane.
inline bool quantize_floats(const float* x, std::size_t n, int frac, std::int16_t* q) noexcept {
  std::size_t i = 0;
  bool finite = true;
#if defined(STAR_SIMD_AVX2)
  const __m256d scale = _mm256_set1_pd(pow2(frac));
  const __m256d lo = _mm256_set1_pd(-32768.0), hi = _mm256_set1_pd(32767.0),
                half = _mm256_set1_pd(0.5);
  const __m256d zero = _mm256_setzero_pd();
  __m256d ok = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
  for (; i + 4 <= n; i += 4) {
    const __m256d v = _mm256_mul_pd(_mm256_cvtps_pd(_mm_loadu_ps(x + i)), scale);
    ok = _mm256_and_pd(ok,
                       _mm256_cmp_pd(_mm256_sub_pd(v, v), zero, _CMP_EQ_OQ));  // false for NaN, inf
    const __m256d t = _mm256_add_pd(_mm256_min_pd(_mm256_max_pd(v, lo), hi), half);
    __m128i k = _mm256_cvttpd_epi32(t);  // truncation towards zero
    // floor: subtract 1 where the truncated value lies above t
    const __m256d gt = _mm256_cmp_pd(_mm256_cvtepi32_pd(k), t, _CMP_GT_OQ);
    // gt is 4 x 64-bit masks; narrow to 4 x 32-bit (-1 / 0) and add.
    const __m256i g = _mm256_castpd_si256(gt);
    const __m128i g32 = _mm_castps_si128(
        _mm_shuffle_ps(_mm_castsi128_ps(_mm256_castsi256_si128(g)),
                       _mm_castsi128_ps(_mm256_extracti128_si256(g, 1)), _MM_SHUFFLE(2, 0, 2, 0)));
    k = _mm_add_epi32(k, g32);
    const __m128i p = _mm_packs_epi32(k, k);
    std::memcpy(q + i, &p, 8);
  }
  finite = _mm256_movemask_pd(ok) == 0xF;
#endif
  for (; i < n; ++i) finite &= (quantize_input(x[i], frac, q + i) == QuantizeResult::ok);
  return finite;
}

// y[o] = f(requantize(acc[o] + bias_acc[o], shift)), f = tanh_q15 or identity.
inline void finish_rows(const std::int64_t* acc, const std::int64_t* bias_acc, int n, int shift,
                        bool tanh, std::int16_t* y) noexcept {
  if (shift > 0) {
    // The common case, written so that it vectorises (AVX-512 has 64-bit
    // arithmetic shifts and min/max; elsewhere it runs as scalar code).
    const std::int64_t half = std::int64_t(1) << (shift - 1);
    for (int o = 0; o < n; ++o) {
      std::int64_t v = (acc[o] + bias_acc[o] + half) >> shift;
      v = v < kInt16Min ? kInt16Min : (v > kInt16Max ? kInt16Max : v);
      const auto z = static_cast<std::int32_t>(v);
      y[o] = static_cast<std::int16_t>(tanh ? tanh_q15_i32(z) : z);
    }
  } else {
    for (int o = 0; o < n; ++o) {
      const std::int16_t z = requantize(acc[o] + bias_acc[o], shift);
      y[o] = tanh ? tanh_q15(z) : z;
    }
  }
}

// One layer, one sample. x: 2 np int16 (the odd tail lane, if any, meets a
// zero weight); xl / xh: scratch of 2 np; acc: scratch of 8 ng.
inline void layer_single(const PackedWeights& P, const std::int16_t* x, std::int16_t* xl,
                         std::int16_t* xh, std::int64_t* acc, const std::int64_t* bias_acc,
                         int shift, bool tanh, std::int16_t* y) noexcept {
#if defined(STAR_SIMD_AVX2) || defined(STAR_SIMD_SSE2)
  split_bytes(x, 2 * P.np, xl, xh);
#endif
  int g = 0;
  for (; g + 4 <= P.ng; g += 4) gemv_groups<4>(P, g, x, xl, xh, acc);
  switch (P.ng - g) {
    case 3:
      gemv_groups<3>(P, g, x, xl, xh, acc);
      break;
    case 2:
      gemv_groups<2>(P, g, x, xl, xh, acc);
      break;
    case 1:
      gemv_groups<1>(P, g, x, xl, xh, acc);
      break;
    default:
      break;
  }
  finish_rows(acc, bias_acc, P.out, shift, tanh, y);
}

// ---------------------------------------------------------------- batched path
//
// A block of kBlock = 8 * kHalves samples is stored pair-interleaved and
// byte-split. For feature pair j (features 2j, 2j+1), sample s = 8 h + l
// (half h, lane l) and t in {0, 1}, element 16 (kHalves j + h) + 2 l + t of
// `lo` and of `hi` holds the bytes of feature 2j + t. One 256-bit load thus
// holds feature pair j of the 8 samples of a half, and vpmaddwd against the
// broadcast weight pair (w[2j], w[2j+1]) gives each sample's partial sum in
// its own int32 lane. With kHalves = 2 (16 samples) two halves share every
// weight broadcast; on the Zen 4 CPU this was tuned on, one half with 8 rows
// per call measured faster (bench/bench_inference.py), so 1 is the default.
// -DSTAR_BLOCK_HALVES=2 selects the other layout (same results).

#if defined(STAR_BLOCK_HALVES)
inline constexpr int kHalves = STAR_BLOCK_HALVES;
#else
inline constexpr int kHalves = 1;
#endif
static_assert(kHalves == 1 || kHalves == 2, "STAR_BLOCK_HALVES must be 1 or 2");
inline constexpr int kBlock = 8 * kHalves;

inline std::size_t split_index(int f, int s) noexcept {
  return std::size_t(16) * (std::size_t(kHalves) * std::size_t(f / 2) + std::size_t(s / 8)) +
         std::size_t(2 * (s % 8) + (f & 1));
}

// Store value v (int16 range) of feature f, sample s, into a split block.
inline void put_split(std::int16_t* lo, std::int16_t* hi, int f, int s, std::int32_t v) noexcept {
  const std::size_t k = split_index(f, s);
  lo[k] = static_cast<std::int16_t>(v & 0xFF);
  hi[k] = static_cast<std::int16_t>(v >> 8);
}

#if defined(STAR_SIMD_AVX2)
inline constexpr bool kHaveBlockKernel = true;

// Fill a split block from m <= kBlock rows of nin int16 features (rows past
// m become zeros): one gather per feature pair and half, then the byte split.
inline void fill_block(const std::int16_t* x, int m, int nin, std::int16_t* lo,
                       std::int16_t* hi) noexcept {
  const int full = nin / 2;  // pairs with both features inside the row
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i mask8 = _mm256_set1_epi16(0xFF);
  for (int h = 0; h < kHalves; ++h) {
    const __m256i idx = _mm256_mullo_epi32(_mm256_add_epi32(lane, _mm256_set1_epi32(8 * h)),
                                           _mm256_set1_epi32(nin));
    const __m256i live = _mm256_cmpgt_epi32(_mm256_set1_epi32(m - 8 * h), lane);
    for (int j = 0; j < full; ++j) {
      // 4 bytes at x + s * nin + 2 j (int16 units, scale 2): features 2j, 2j+1 of row s.
      const __m256i v = _mm256_mask_i32gather_epi32(
          _mm256_setzero_si256(), reinterpret_cast<const int*>(x + 2 * j), idx, live, 2);
      const std::size_t at =
          std::size_t(16) * (std::size_t(kHalves) * std::size_t(j) + std::size_t(h));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(lo + at), _mm256_and_si256(v, mask8));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(hi + at), _mm256_srai_epi16(v, 8));
    }
  }
  if (nin % 2 != 0) {  // last feature alone; its pair partner is a zero weight
    for (int s = 0; s < kBlock; ++s) {
      put_split(lo, hi, nin - 1, s,
                s < m ? x[std::size_t(s) * std::size_t(nin) + std::size_t(nin - 1)] : 0);
      put_split(lo, hi, nin, s, 0);
    }
  }
}

// Vector versions of the finishing arithmetic, lane for lane the same as
// requantize() (shift > 0) and tanh_q15_i32().
inline __m256i srai_epi64_var(__m256i v, __m128i count) noexcept {
#if defined(__AVX512VL__)
  return _mm256_sra_epi64(v, count);
#else
  // Logical shift, then restore the sign: (v >>> s ^ m) - m, m = 2^63 >>> s.
  const __m256i m = _mm256_srl_epi64(_mm256_set1_epi64x(INT64_MIN), count);
  return _mm256_sub_epi64(_mm256_xor_si256(_mm256_srl_epi64(v, count), m), m);
#endif
}
inline __m256i clamp_epi64_int16(__m256i v) noexcept {
  const __m256i hi = _mm256_set1_epi64x(kInt16Max);
  const __m256i lo = _mm256_set1_epi64x(kInt16Min);
#if defined(__AVX512VL__)
  return _mm256_max_epi64(_mm256_min_epi64(v, hi), lo);
#else
  v = _mm256_blendv_epi8(v, hi, _mm256_cmpgt_epi64(v, hi));
  return _mm256_blendv_epi8(v, lo, _mm256_cmpgt_epi64(lo, v));
#endif
}
// [a0 a1 a2 a3], [b0 b1 b2 b3] int64 (int32-range values) -> 8 int32 lanes.
inline __m256i pack_epi64_epi32(__m256i a, __m256i b) noexcept {
  const __m256i idx = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
  return _mm256_permute2x128_si256(_mm256_permutevar8x32_epi32(a, idx),
                                   _mm256_permutevar8x32_epi32(b, idx), 0x20);
}
inline __m256i tanh_q15_epi32(__m256i z) noexcept {
  const __m256i a = _mm256_abs_epi32(z);
  const __m256i k = _mm256_min_epi32(_mm256_srai_epi32(a, kTanhSegmentShift),
                                     _mm256_set1_epi32(kTanhTableSize - 2));
  const __m256i r = _mm256_sub_epi32(a, _mm256_slli_epi32(k, kTanhSegmentShift));
  const __m256i e = _mm256_i32gather_epi32(reinterpret_cast<const int*>(kTanhPacked.v), k, 4);
  const __m256i lo = _mm256_and_si256(e, _mm256_set1_epi32(0xFFFF));
  const __m256i d = _mm256_srai_epi32(e, 16);
  const __m256i t = _mm256_srai_epi32(
      _mm256_add_epi32(_mm256_mullo_epi32(d, r), _mm256_set1_epi32(1 << (kTanhSegmentShift - 1))),
      kTanhSegmentShift);
  return _mm256_sign_epi32(_mm256_add_epi32(lo, t), z);  // z = 0 gives 0 = tanh(0)
}

// The exact sums of one row for the 8 samples of a block, as int64 lanes:
// one 512-bit vector with AVX-512, two 256-bit vectors without.
struct Acc8 {
#if defined(__AVX512F__)
  __m512i t;
  void reset(std::int64_t bias) noexcept { t = _mm512_set1_epi64(bias); }
  // += L + 256 H (L, H: 8 int32 lanes of split partial sums). The maskz_
  // forms (all lanes on) avoid GCC 12's false -Wmaybe-uninitialized on the
  // plain intrinsics' undefined pass-through operand.
  void add(__m256i L, __m256i H) noexcept {
    constexpr __mmask8 all = 0xFF;
    const __m512i l = _mm512_maskz_cvtepi32_epi64(all, L);
    const __m512i h = _mm512_maskz_slli_epi64(all, _mm512_maskz_cvtepi32_epi64(all, H), 8);
    t = _mm512_add_epi64(t, _mm512_add_epi64(l, h));
  }
  // sat16((t + 2^(s-1)) >> s) as 8 int32 lanes, s >= 1.
  __m256i requantize(__m128i count, std::int64_t half) const noexcept {
    constexpr __mmask8 all = 0xFF;
    const __m512i q =
        _mm512_maskz_sra_epi64(all, _mm512_add_epi64(t, _mm512_set1_epi64(half)), count);
    const __m512i c =
        _mm512_maskz_max_epi64(all, _mm512_maskz_min_epi64(all, q, _mm512_set1_epi64(kInt16Max)),
                               _mm512_set1_epi64(kInt16Min));
    return _mm512_maskz_cvtepi64_epi32(all, c);
  }
  void store(std::int64_t* p) const noexcept { _mm512_storeu_si512(p, t); }
#else
  __m256i t0, t1;
  void reset(std::int64_t bias) noexcept { t0 = t1 = _mm256_set1_epi64x(bias); }
  void add(__m256i L, __m256i H) noexcept {
    const __m256i l0 = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(L));
    const __m256i l1 = _mm256_cvtepi32_epi64(_mm256_extracti128_si256(L, 1));
    const __m256i h0 = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(H));
    const __m256i h1 = _mm256_cvtepi32_epi64(_mm256_extracti128_si256(H, 1));
    t0 = _mm256_add_epi64(t0, _mm256_add_epi64(l0, _mm256_slli_epi64(h0, 8)));
    t1 = _mm256_add_epi64(t1, _mm256_add_epi64(l1, _mm256_slli_epi64(h1, 8)));
  }
  __m256i requantize(__m128i count, std::int64_t half) const noexcept {
    const __m256i h = _mm256_set1_epi64x(half);
    const __m256i q0 = clamp_epi64_int16(srai_epi64_var(_mm256_add_epi64(t0, h), count));
    const __m256i q1 = clamp_epi64_int16(srai_epi64_var(_mm256_add_epi64(t1, h), count));
    return pack_epi64_epi32(q0, q1);
  }
  void store(std::int64_t* p) const noexcept {
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), t0);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(p + 4), t1);
  }
#endif
};

// Rows o..o+R-1 (o even) of a layer for the kBlock samples of a split
// block. Results go to the next layer's split block (nlo/nhi) or, for the
// last layer, to y[s * ystride + o + r].
template <int R>
inline void block_rows(const PackedWeights& P, int o, const std::int16_t* lo,
                       const std::int16_t* hi, const std::int64_t* bias_acc, int shift, bool tanh,
                       std::int16_t* nlo, std::int16_t* nhi, std::int16_t* y,
                       int ystride) noexcept {
  constexpr int NH = kHalves;
  const int np = P.np;
  const std::int16_t* wrow[R];
  for (int r = 0; r < R; ++r) wrow[r] = P.data() + P.index(o + r, 0);
  // Per row and half, the 8 samples' exact sums.
  Acc8 T[R][NH];
  for (int r = 0; r < R; ++r) {
    for (int h = 0; h < NH; ++h) T[r][h].reset(bias_acc[o + r]);
  }
  for (int c0 = 0; c0 < np; c0 += kChunkSteps) {
    const int c1 = std::min(np, c0 + kChunkSteps);
    __m256i L[R][NH], H[R][NH];
    for (int r = 0; r < R; ++r) {
      for (int h = 0; h < NH; ++h) L[r][h] = H[r][h] = _mm256_setzero_si256();
    }
    for (int j = c0; j < c1; ++j) {
      __m256i a[NH], b[NH];
      for (int h = 0; h < NH; ++h) {
        a[h] = load256(lo + 16 * (NH * j + h));
        b[h] = load256(hi + 16 * (NH * j + h));
      }
      for (int r = 0; r < R; ++r) {
        const __m256i wv = _mm256_set1_epi32(load_pair(wrow[r] + 16 * std::size_t(j)));
        for (int h = 0; h < NH; ++h) {
          L[r][h] = dp_i16(L[r][h], wv, a[h]);
          H[r][h] = dp_i16(H[r][h], wv, b[h]);
        }
      }
    }
    for (int r = 0; r < R; ++r) {
      for (int h = 0; h < NH; ++h) T[r][h].add(L[r][h], H[r][h]);
    }
  }
  // Requantise (+ tanh): Z[r][h] = 8 int32 lanes, one per sample.
  __m256i Z[R][NH];
  if (shift > 0) {
    const __m128i cnt = _mm_cvtsi32_si128(shift);
    const std::int64_t half = std::int64_t(1) << (shift - 1);
    for (int r = 0; r < R; ++r) {
      for (int h = 0; h < NH; ++h) {
        Z[r][h] = T[r][h].requantize(cnt, half);
        if (tanh) Z[r][h] = tanh_q15_epi32(Z[r][h]);
      }
    }
  } else {
    for (int r = 0; r < R; ++r) {
      for (int h = 0; h < NH; ++h) {
        std::int64_t t[8];
        alignas(32) std::int32_t z[8];
        T[r][h].store(t);
        for (int l = 0; l < 8; ++l) {
          const std::int16_t q = requantize(t[l], shift);
          z[l] = tanh ? tanh_q15(q) : q;
        }
        Z[r][h] = _mm256_load_si256(reinterpret_cast<const __m256i*>(z));
      }
    }
  }
  if (nlo != nullptr) {
    // Rows (o + r, o + r + 1) form feature pair (o + r) / 2 of the next block:
    // int16 lanes [z_r(l0), z_r+1(l0), z_r(l1), ...], then split into bytes.
    const __m256i mask16 = _mm256_set1_epi32(0xFFFF);
    const __m256i mask8 = _mm256_set1_epi16(0xFF);
    for (int r = 0; r < R; r += 2) {
      for (int h = 0; h < NH; ++h) {
        const __m256i odd = (r + 1 < R) ? Z[r + 1][h] : _mm256_setzero_si256();
        const __m256i v =
            _mm256_or_si256(_mm256_and_si256(Z[r][h], mask16), _mm256_slli_epi32(odd, 16));
        const std::size_t at =
            std::size_t(16) * (std::size_t(NH) * std::size_t((o + r) / 2) + std::size_t(h));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(nlo + at), _mm256_and_si256(v, mask8));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(nhi + at), _mm256_srai_epi16(v, 8));
      }
    }
  } else {
    for (int r = 0; r < R; ++r) {
      for (int h = 0; h < NH; ++h) {
        alignas(32) std::int32_t z[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(z), Z[r][h]);
        for (int l = 0; l < 8; ++l) {
          y[std::size_t(8 * h + l) * std::size_t(ystride) + std::size_t(o + r)] =
              static_cast<std::int16_t>(z[l]);
        }
      }
    }
  }
}

// Rows per call of block_rows: accumulators use 2 * kBlockRows * kHalves of
// the vector registers (32 with AVX-512VL, 16 without).
#if defined(__AVX512VL__)
inline constexpr int kBlockRows = 8 / kHalves;
#else
inline constexpr int kBlockRows = 4;
#endif

template <int R>
inline void block_tail(const PackedWeights& P, int o, int left, const std::int16_t* lo,
                       const std::int16_t* hi, const std::int64_t* bias_acc, int shift, bool tanh,
                       std::int16_t* nlo, std::int16_t* nhi, std::int16_t* y,
                       int ystride) noexcept {
  if constexpr (R > 0) {
    if (left == R) {
      block_rows<R>(P, o, lo, hi, bias_acc, shift, tanh, nlo, nhi, y, ystride);
    } else {
      block_tail<R - 1>(P, o, left, lo, hi, bias_acc, shift, tanh, nlo, nhi, y, ystride);
    }
  }
}

// One layer for the kBlock samples of a split block.
inline void layer_block(const PackedWeights& P, const std::int16_t* lo, const std::int16_t* hi,
                        const std::int64_t* bias_acc, int shift, bool tanh, std::int16_t* nlo,
                        std::int16_t* nhi, std::int16_t* y, int ystride) noexcept {
  int o = 0;
  for (; o + kBlockRows <= P.out; o += kBlockRows) {
    block_rows<kBlockRows>(P, o, lo, hi, bias_acc, shift, tanh, nlo, nhi, y, ystride);
  }
  block_tail<kBlockRows - 1>(P, o, P.out - o, lo, hi, bias_acc, shift, tanh, nlo, nhi, y, ystride);
}
#else
inline constexpr bool kHaveBlockKernel = false;
#endif

}  // namespace detail
}  // namespace star
