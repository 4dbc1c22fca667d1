// Batched kernels of the float32 network (used by star/mlp.hpp): AVX2 + FMA
// (16 samples a block, below) and AVX-512 (32 samples, star::detail::avx512,
// at the end), chosen when the program runs (star/simd.hpp).
//
// Sixteen samples at a time, one per float lane of two vectors: a block
// stores feature f of the 16 samples at elements 16 f .. 16 f + 15, so two
// loads give every sample's feature and two FMAs with the broadcast weight
// W[o][f] add its product to each sample's sum. Activations stay in the block from layer to layer
// and weights are read once per block. tanh is computed here (tanh_ps), not by Eigen, with an
// absolute error below 1e-6 (tested); the results therefore differ from the portable (Eigen) path
// in the last bits, well inside the 1e-4 the fp32 network's tests allow against a float64
// reference.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "star/simd.hpp"

namespace star::detail {

// A float layer packed for the one-sample kernel: w[(g in + f) 8 + l] =
// W[8 g + l][f], b[8 g + l] = bias (zero past out).
struct Fp32Packed {
  int ng = 0;
  std::vector<float> w, b;
  Fp32Packed(const float* W, const float* bias, int in, int out)
      : ng((out + 7) / 8),
        w(std::size_t(ng) * std::size_t(in) * 8, 0.0f),
        b(std::size_t(ng) * 8, 0.0f) {
    for (int o = 0; o < out; ++o) {
      b[std::size_t(o)] = bias[o];
      for (int f = 0; f < in; ++f)
        w[(std::size_t(o / 8) * std::size_t(in) + std::size_t(f)) * 8 + std::size_t(o % 8)] =
            W[std::size_t(o) * std::size_t(in) + std::size_t(f)];
    }
  }
};

}  // namespace star::detail

#if defined(STAR_HAVE_AVX2_KERNELS)
STAR_AVX2_BEGIN
namespace star::detail::avx2 {

inline constexpr int kFp32Block = 16;

// tanh(x) ~ c P(c^2) / Q(c^2), c = x clamped to [-8.5, 8.5]: a rational
// minimax fit, P of degree 5 and Q of degree 3 in c^2
// (experiments/tanh/fit_tanh_f32.py). At most 3.0e-7 from tanh (float64 fit
// 3.1e-8; the rest is float32 rounding; tested over [-20, 20]); exactly odd,
// 0 at 0. 13 instructions: against the expm1 form before it (24, with a
// range reduction; 1.5e-7) the fp32 kernel ran 1.2-1.3x faster at K <= 69,
// where tanh was 32-47% of its time (Zen 3).
inline __m256 tanh_ps(__m256 x) noexcept {
  const __m256 c = _mm256_max_ps(_mm256_min_ps(x, _mm256_set1_ps(8.5f)), _mm256_set1_ps(-8.5f));
  const __m256 z = _mm256_mul_ps(c, c);
  __m256 p = _mm256_set1_ps(2.0274625728289308e-11f);
  p = _mm256_fmadd_ps(p, z, _mm256_set1_ps(-1.3530138787132273e-08f));
  p = _mm256_fmadd_ps(p, z, _mm256_set1_ps(9.505911293672398e-06f));
  p = _mm256_fmadd_ps(p, z, _mm256_set1_ps(0.0029459884390234947f));
  p = _mm256_fmadd_ps(p, z, _mm256_set1_ps(0.1294233500957489f));
  p = _mm256_fmadd_ps(p, z, _mm256_set1_ps(0.9999998211860657f));
  __m256 q = _mm256_set1_ps(0.00023164154845289886f);
  q = _mm256_fmadd_ps(q, z, _mm256_set1_ps(0.023865388706326485f));
  q = _mm256_fmadd_ps(q, z, _mm256_set1_ps(0.46275606751441956f));
  q = _mm256_fmadd_ps(q, z, _mm256_set1_ps(1.0f));
  return _mm256_div_ps(_mm256_mul_ps(c, p), q);
}

// y[i] = tanh_ps(x[i]) for i < n (the tests' view of tanh_ps).
inline void tanh_f32(const float* x, std::size_t n, float* y) noexcept {
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(y + i, tanh_ps(_mm256_loadu_ps(x + i)));
  alignas(32) float t[8] = {};
  for (std::size_t k = 0; i + k < n; ++k) t[k] = x[i + k];
  _mm256_store_ps(t, tanh_ps(_mm256_load_ps(t)));
  for (std::size_t k = 0; i + k < n; ++k) y[i + k] = t[k];
}

// Index of the first element of x[0..n) that is NaN or inf, or n.
inline std::size_t first_non_finite(const float* x, std::size_t n) noexcept {
  const __m256i exp_mask = _mm256_set1_epi32(0x7F800000);
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256i v =
        _mm256_and_si256(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(x + i)), exp_mask);
    if (!_mm256_testz_si256(_mm256_cmpeq_epi32(v, exp_mask), _mm256_set1_epi32(-1))) break;
  }
  for (; i < n; ++i) {
    std::uint32_t bits;
    std::memcpy(&bits, x + i, sizeof bits);
    if ((bits & 0x7F800000u) == 0x7F800000u) return i;
  }
  return n;
}

// Block from m <= 16 rows of nin floats (rows past m become zeros): feature
// f of sample s at element 16 f + s.
inline void fill_block_f32(const float* x, int m, int nin, float* blk) noexcept {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  STAR_UNROLL
  for (int h = 0; h < 2; ++h) {
    const __m256i s = _mm256_add_epi32(lane, _mm256_set1_epi32(8 * h));
    const __m256i idx = _mm256_mullo_epi32(s, _mm256_set1_epi32(nin));
    const __m256 live = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(m), s));
    for (int f = 0; f < nin; ++f)
      _mm256_storeu_ps(blk + 16 * f + 8 * h,
                       _mm256_mask_i32gather_ps(_mm256_setzero_ps(), x + f, idx, live, 4));
  }
}

// Rows o..o+R-1 of layer (W row-major out x in, b) for a block, before the
// activation: into the next block (nblk) or, for the last layer, into
// y[s * ystride + o + r]. R rows x 2 vectors of 8 samples: 2 R accumulators.
template <int R>
inline void f32_rows(const float* W, const float* b, int in, int o, const float* blk, float* nblk,
                     float* y, int ystride) noexcept {
  const float* w[R];
  __m256 lo[R], hi[R];
  STAR_UNROLL
  for (int r = 0; r < R; ++r) {
    w[r] = W + std::size_t(o + r) * std::size_t(in);
    lo[r] = hi[r] = _mm256_broadcast_ss(b + o + r);
  }
  for (int f = 0; f < in; ++f) {
    const __m256 x0 = _mm256_loadu_ps(blk + 16 * f);
    const __m256 x1 = _mm256_loadu_ps(blk + 16 * f + 8);
    STAR_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m256 wv = _mm256_broadcast_ss(w[r] + f);
      lo[r] = _mm256_fmadd_ps(wv, x0, lo[r]);
      hi[r] = _mm256_fmadd_ps(wv, x1, hi[r]);
    }
  }
  if (nblk != nullptr) {
    STAR_UNROLL
    for (int r = 0; r < R; ++r) {
      _mm256_storeu_ps(nblk + 16 * (o + r), lo[r]);
      _mm256_storeu_ps(nblk + 16 * (o + r) + 8, hi[r]);
    }
    return;
  }
  alignas(32) float v[R][16];
  STAR_UNROLL
  for (int r = 0; r < R; ++r) {
    _mm256_store_ps(v[r], lo[r]);
    _mm256_store_ps(v[r] + 8, hi[r]);
  }
  for (int s = 0; s < 16; ++s) {
    for (int r = 0; r < R; ++r)
      y[std::size_t(s) * std::size_t(ystride) + std::size_t(o + r)] = v[r][s];
  }
}

// Rows per call: 12 accumulators, 2 inputs and a weight in the 16 registers.
inline constexpr int kFp32Rows = 6;

template <int R>
inline void f32_tail(const float* W, const float* b, int in, int o, int left, const float* blk,
                     float* nblk, float* y, int ystride) noexcept {
  if constexpr (R > 0) {
    if (left == R) {
      f32_rows<R>(W, b, in, o, blk, nblk, y, ystride);
    } else {
      f32_tail<R - 1>(W, b, in, o, left, blk, nblk, y, ystride);
    }
  }
}

// One layer for the 16 samples of a block.
inline void f32_layer_block(const float* W, const float* b, int in, int out, bool tanh,
                            const float* blk, float* nblk, float* y, int ystride) noexcept {
  int o = 0;
  for (; o + kFp32Rows <= out; o += kFp32Rows)
    f32_rows<kFp32Rows>(W, b, in, o, blk, nblk, y, ystride);
  f32_tail<kFp32Rows - 1>(W, b, in, o, out - o, blk, nblk, y, ystride);
  if (tanh && nblk != nullptr) {
    for (int k = 0; k < 2 * out; ++k)
      _mm256_storeu_ps(nblk + 8 * k, tanh_ps(_mm256_loadu_ps(nblk + 8 * k)));
  }
}

// ------------------------------------------------------------ one sample
//
// One sample: 8 output rows per vector (weights packed by groups of 8 rows,
// Fp32Packed), the input feature broadcast; two FMA chains per group (even
// and odd features) cover the FMA latency.

// y[8 g .. 8 g + 7] = W x + b for row groups g0 .. g0 + G - 1 (y and b padded
// to whole groups).
template <int G>
inline void f32_gemv_groups(const float* wg, int in, int g0, const float* x, const float* b,
                            float* y) noexcept {
  __m256 e[G], o[G];
  STAR_UNROLL
  for (int k = 0; k < G; ++k) {
    e[k] = _mm256_loadu_ps(b + 8 * (g0 + k));
    o[k] = _mm256_setzero_ps();
  }
  const float* w = wg + std::size_t(g0) * std::size_t(in) * 8;
  const std::size_t gs = std::size_t(in) * 8;  // floats per group
  int f = 0;
  for (; f + 2 <= in; f += 2) {
    const __m256 x0 = _mm256_broadcast_ss(x + f);
    const __m256 x1 = _mm256_broadcast_ss(x + f + 1);
    STAR_UNROLL
    for (int k = 0; k < G; ++k) {
      e[k] = _mm256_fmadd_ps(_mm256_loadu_ps(w + k * gs + 8 * std::size_t(f)), x0, e[k]);
      o[k] = _mm256_fmadd_ps(_mm256_loadu_ps(w + k * gs + 8 * std::size_t(f + 1)), x1, o[k]);
    }
  }
  if (f < in) {
    const __m256 x0 = _mm256_broadcast_ss(x + f);
    STAR_UNROLL
    for (int k = 0; k < G; ++k)
      e[k] = _mm256_fmadd_ps(_mm256_loadu_ps(w + k * gs + 8 * std::size_t(f)), x0, e[k]);
  }
  STAR_UNROLL
  for (int k = 0; k < G; ++k) _mm256_storeu_ps(y + 8 * (g0 + k), _mm256_add_ps(e[k], o[k]));
}

// One layer, one sample: y (8 ng floats) = act(W x + b).
inline void f32_layer_single(const float* wg, const float* b, int in, int ng, bool tanh,
                             const float* x, float* y) noexcept {
  for_row_groups(ng,
                 [&](auto G, int g) { f32_gemv_groups<decltype(G)::value>(wg, in, g, x, b, y); });
  if (tanh) {
    for (int k = 0; k < ng; ++k) _mm256_storeu_ps(y + 8 * k, tanh_ps(_mm256_loadu_ps(y + 8 * k)));
  }
}

}  // namespace star::detail::avx2
STAR_AVX2_END

// ------------------------------------------------------------ AVX-512
//
// Thirty-two samples a block, two zmm vectors: feature f of the 32 samples at
// elements 32 f .. 32 f + 31. A row group of 8 rows at a time (Fp32Packed's
// layout: the 8 weights of feature f contiguous): 16 accumulators, each
// weight broadcast once for two FMAs. The tanh is tanh_ps's rational function
// with the division as vrcp14ps and one Newton step (relative error about
// 2^-23, so at most 1 ulp more than tanh_ps; tested to 1e-6 like it); it is
// taken in registers, before the group's rows are stored.
STAR_TARGET_BEGIN(STAR_TARGET_AVX512)
namespace star::detail::avx512 {

inline constexpr int kFp32Block = 32;

inline __m512 tanh_ps(__m512 x) noexcept {
  const __m512 c = _mm512_max_ps(_mm512_min_ps(x, _mm512_set1_ps(8.5f)), _mm512_set1_ps(-8.5f));
  const __m512 z = _mm512_mul_ps(c, c);
  __m512 p = _mm512_set1_ps(2.0274625728289308e-11f);
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(-1.3530138787132273e-08f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(9.505911293672398e-06f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(0.0029459884390234947f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(0.1294233500957489f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(0.9999998211860657f));
  __m512 q = _mm512_set1_ps(0.00023164154845289886f);
  q = _mm512_fmadd_ps(q, z, _mm512_set1_ps(0.023865388706326485f));
  q = _mm512_fmadd_ps(q, z, _mm512_set1_ps(0.46275606751441956f));
  q = _mm512_fmadd_ps(q, z, _mm512_set1_ps(1.0f));
  __m512 r = _mm512_rcp14_ps(q);
  r = _mm512_fmadd_ps(_mm512_fnmadd_ps(q, r, _mm512_set1_ps(1.0f)), r, r);
  return _mm512_mul_ps(_mm512_mul_ps(c, p), r);
}

// y[i] = tanh_ps(x[i]) for i < n (the tests' view of tanh_ps).
inline void tanh_f32(const float* x, std::size_t n, float* y) noexcept {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(y + i, tanh_ps(_mm512_loadu_ps(x + i)));
  if (i == n) return;
  const auto k = static_cast<__mmask16>((1u << (n - i)) - 1u);
  _mm512_mask_storeu_ps(y + i, k, tanh_ps(_mm512_maskz_loadu_ps(k, x + i)));
}

// Block from m <= 32 rows of nin floats (rows past m become zeros).
inline void fill_block_f32(const float* x, int m, int nin, float* blk) noexcept {
  const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  STAR_UNROLL
  for (int h = 0; h < 2; ++h) {
    const int live_n = std::min(16, std::max(0, m - 16 * h));
    const auto live = static_cast<__mmask16>(live_n >= 16 ? 0xFFFFu : (1u << live_n) - 1u);
    const __m512i idx = _mm512_mullo_epi32(_mm512_add_epi32(lane, _mm512_set1_epi32(16 * h)),
                                           _mm512_set1_epi32(nin));
    for (int f = 0; f < nin; ++f)
      _mm512_storeu_ps(blk + 32 * f + 16 * h,
                       _mm512_mask_i32gather_ps(_mm512_setzero_ps(), live, idx, x + f, 4));
  }
}

// Row group g (rows 8 g .. 8 g + rows - 1) of a layer for a block: into the
// next block (nblk, after the tanh if any) or, for the last layer, into
// y[s * ystride + 8 g + r]. wg, b: Fp32Packed's w and b.
inline void f32_group(const float* wg, const float* b, int in, int g, int rows, bool tanh,
                      const float* blk, float* nblk, float* y, int ystride) noexcept {
  __m512 lo[8], hi[8];
  STAR_UNROLL
  for (int r = 0; r < 8; ++r) lo[r] = hi[r] = _mm512_set1_ps(b[8 * g + r]);
  const float* w = wg + std::size_t(g) * std::size_t(in) * 8;
  for (int f = 0; f < in; ++f) {
    const __m512 x0 = _mm512_loadu_ps(blk + 32 * f);
    const __m512 x1 = _mm512_loadu_ps(blk + 32 * f + 16);
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) {
      const __m512 wv = _mm512_set1_ps(w[8 * f + r]);
      lo[r] = _mm512_fmadd_ps(wv, x0, lo[r]);
      hi[r] = _mm512_fmadd_ps(wv, x1, hi[r]);
    }
  }
  if (nblk != nullptr) {
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) {
      if (r >= rows) break;
      float* dst = nblk + 32 * (8 * g + r);
      _mm512_storeu_ps(dst, tanh ? tanh_ps(lo[r]) : lo[r]);
      _mm512_storeu_ps(dst + 16, tanh ? tanh_ps(hi[r]) : hi[r]);
    }
    return;
  }
  alignas(64) float v[8][32];
  STAR_UNROLL
  for (int r = 0; r < 8; ++r) {
    _mm512_store_ps(v[r], lo[r]);
    _mm512_store_ps(v[r] + 16, hi[r]);
  }
  for (int s = 0; s < 32; ++s) {
    for (int r = 0; r < rows; ++r)
      y[std::size_t(s) * std::size_t(ystride) + std::size_t(8 * g + r)] = v[r][s];
  }
}

// One layer for the 32 samples of a block.
inline void f32_layer_block(const float* wg, const float* b, int in, int out, bool tanh,
                            const float* blk, float* nblk, float* y, int ystride) noexcept {
  for (int g = 0; 8 * g < out; ++g)
    f32_group(wg, b, in, g, std::min(8, out - 8 * g), tanh, blk, nblk, y, ystride);
}

}  // namespace star::detail::avx512
STAR_TARGET_END
#endif
