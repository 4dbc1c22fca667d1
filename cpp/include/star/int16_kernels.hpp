// Kernels of the int16 network (used by star/mlp.hpp). Every kernel computes
// the exact integer sums of the plain reference loops (Int16Mlp::
// forward_q_reference), so which one runs never changes a result; the C++
// tests compare them.
//
// Exactness. A vpmaddwd / pmaddwd lane step adds the pair product
// w0 x0 + w1 x1 to an int32 lane. Any int16 x has |x| <= 32768, so a lane
// that adds the pairs of a chunk of features holds at most
// 32768 * sum |w| over the chunk. PackedWeights cuts each layer's features
// into chunks with sum |w| <= 65535 for every row (decided once, from the
// weights), so a chunk's lane sum stays below 2^31; after each chunk the
// lanes are added to a running sum that cannot overflow: two int32 parts
// (AccHL, the batched kernel's usual case), float64 lanes (AccF64) or int64
// lanes. One pair always fits: weights never hold -32768 (fixed_point.hpp),
// so |w0| + |w1| <= 65534. Trained actors' hidden layers get chunks of
// 1.6-6.0 pairs on average, their first layer a single chunk.
//
// Weights are stored once, in groups of 8 output rows with feature pairs
// interleaved (PackedWeights), which serves both kernels:
//   gemv_groups   one sample: 8 outputs per int32 lane vector, the input
//                 pair (x[2j], x[2j+1]) broadcast; no horizontal sums (the
//                 single-sample path; SSE2, or AVX2 where the CPU has it).
//   layer_block   8 samples, one per int32 lane: the input stored
//                 pair-interleaved, each weight pair broadcast (the batched
//                 path; AVX2). Weights are read once per block.
// The AVX2 kernels are chosen when the program runs (star/simd.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#if !defined(STAR_NO_SIMD) && defined(__SSE2__)
#include <emmintrin.h>
#define STAR_SIMD_SSE2 1
#endif

#include "star/fixed_point.hpp"
#include "star/simd.hpp"
#include "star/tanh_unit.hpp"

namespace star {

// The name of the kernel that runs now (star/simd.hpp: scalar, avx2,
// avxvnni, avx512, avx512vnni).
inline const char* simd_kernel_name() noexcept { return kernel_name(active_kernel()); }

namespace detail {

inline int num_pairs(int n) noexcept { return (n + 1) / 2; }
inline int num_groups(int n) noexcept { return (n + 7) / 8; }

// W (out x in, row-major) rearranged as
//   w[(g * np + j) * 16 + 2 l + t] = W[8 g + l][2 j + t]   (zero outside W)
// for np = ceil(in / 2) feature pairs and ng = ceil(out / 8) row groups, and
// the layer's int32 chunks: pair indices chunk_end[0] < chunk_end[1] < ... =
// np such that every row's sum |w| over a chunk's features is <= 65535.
struct PackedWeights {
  static constexpr std::int64_t kMaxChunkL1 = 65535;
  int in = 0, out = 0, np = 0, ng = 0;
  std::vector<std::int16_t> w;
  std::vector<int> chunk_end;
  // The same for each quad of 4 rows alone and for each group of 8 (longer
  // chunks: only those rows bound them; for a 1 MB actor's hidden layers 45.6
  // and 50 chunks a row against 76), for the batched kernels, which hold 4
  // rows' sums (int16_256.inc) or 8 rows' (int16_512.inc) in their own
  // registers: quad q's (rows 4 q .. 4 q + 3) chunks end at quad_end[c] for c
  // in [quad_begin[q], quad_begin[q + 1]), group g's (rows 8 g .. 8 g + 7) at
  // group_end[c] for c in [group_begin[g], group_begin[g + 1]).
  std::vector<int> quad_begin, quad_end, group_begin, group_end;
  std::size_t max_chunks = 0;  // the most chunks any row's sum is cut into
  // Chunks of one length per group, for the avx512vnni kernel's int32-parts
  // path (int16_512.inc, group_uniform_hl). The order of the pairs in a sum
  // does not change it, so a group's pairs may be visited in any order: here
  // they are packed into ceil(np / L) chunks of at most L pairs (pack_uniform),
  // each within kMaxChunkL1 in every row of the group, padded to exactly L
  // with a zero-weight pair, so every chunk's loop has the same trip count and
  // can be written out (the greedy chunks' counts vary from chunk to chunk,
  // and their loop exits cost about 9% at K = 413). L is the largest that
  // packs, at most kMaxUniform, and only where that gives no more chunks than
  // group_end (so max_chunks still bounds them): a 1 MB actor's hidden layers
  // get L = 5, 42 chunks a group against 50. Group g (uni_len[g] = L > 0)
  // visits the entries [uni_begin[g], uni_begin[g + 1]): uni_off = 64 j for
  // pair j (its byte offset in a 16-sample block), uni_w its 8 rows' weight
  // pairs (zero for padding), a copy in that order. uni_len[g] = 0: the group
  // runs group_end's chunks (packing failed, one chunk already, or more than
  // kMaxUniformPairs pairs, where packing would cost too much at build time).
  static constexpr int kMaxUniform = 12, kMaxUniformPairs = 1024;
  std::vector<int> uni_len;            // per group: L, or 0 (group_end's chunks)
  std::vector<std::size_t> uni_begin;  // per group: its first entry in uni_off
  std::vector<int> uni_off;            // 64 j for each pair j visited, in order
  std::vector<std::int16_t> uni_w;     // 16 weights (8 rows x 2) for each entry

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
    // Greedy: a chunk ends before the pair that would take some row past the bound.
    std::vector<std::int64_t> l1(std::size_t(out), 0);
    for (int j = 0; j < np; ++j) {
      bool fits = true;
      for (int o = 0; o < out; ++o)
        fits = fits && l1[std::size_t(o)] + pair_l1(o, j) <= kMaxChunkL1;
      if (!fits) {
        chunk_end.push_back(j);
        std::fill(l1.begin(), l1.end(), 0);
      }
      for (int o = 0; o < out; ++o) l1[std::size_t(o)] += pair_l1(o, j);
    }
    chunk_end.push_back(np);
    max_chunks = chunk_end.size();
    row_chunks(4, quad_begin, quad_end);
    row_chunks(8, group_begin, group_end);
    uniform_chunks();
  }
  // uni_len, uni_begin, uni_off and uni_w (see there).
  void uniform_chunks() {
    uni_begin.push_back(0);
    std::vector<int> bin_of, shorter;
    std::vector<std::int64_t> v;
    for (int g = 0; g < ng; ++g) {
      const int n = std::min(8, out - 8 * g);
      const int greedy = group_begin[std::size_t(g) + 1] - group_begin[std::size_t(g)];
      if (greedy < 2 || np > kMaxUniformPairs) {  // one chunk already, or too long to pack
        uni_len.push_back(0);
        uni_begin.push_back(uni_off.size());
        continue;
      }
      // v[8 j + l] = pair j's sum |w| in row l; no chunk count can be below
      // the largest row's sum |w| / bound.
      v.assign(std::size_t(np) * 8, 0);
      std::int64_t most = 0;
      for (int l = 0; l < n; ++l) {
        std::int64_t t = 0;
        for (int j = 0; j < np; ++j) {
          v[std::size_t(j) * 8 + std::size_t(l)] = pair_l1(8 * g + l, j);
          t += v[std::size_t(j) * 8 + std::size_t(l)];
        }
        most = std::max(most, t);
      }
      const int least =
          static_cast<int>(std::max<std::int64_t>(1, (most + kMaxChunkL1 - 1) / kMaxChunkL1));
      int len = 0;
      for (int L = std::min(kMaxUniform, (np + least - 1) / least); L >= 1; --L) {
        if ((np + L - 1) / L > greedy) break;  // no fewer chunks than group_end's
        if (pack_uniform(v, L, bin_of)) {
          len = L;
          break;
        }
      }
      // The same number of chunks with fewer padding pairs, where it packs
      // (4 KB actor: 11 pairs in 3 chunks of 4, not 5).
      if (len > 0) {
        const int nb = (np + len - 1) / len;
        for (int L = (np + nb - 1) / nb; L < len; ++L) {
          if (pack_uniform(v, L, shorter)) {
            len = L;
            bin_of.swap(shorter);
            break;
          }
        }
      }
      uni_len.push_back(len);
      if (len > 0) {
        const int nb = (np + len - 1) / len;
        for (int b = 0; b < nb; ++b) {
          int k = 0;
          for (int j = 0; j < np; ++j) {
            if (bin_of[std::size_t(j)] != b) continue;
            uni_off.push_back(64 * j);
            const auto* src = w.data() + (std::size_t(g) * std::size_t(np) + std::size_t(j)) * 16;
            uni_w.insert(uni_w.end(), src, src + 16);
            ++k;
          }
          for (; k < len; ++k) {  // padding: pair 0's samples against zero weights
            uni_off.push_back(0);
            uni_w.insert(uni_w.end(), 16, std::int16_t(0));
          }
        }
      }
      uni_begin.push_back(uni_off.size());
    }
  }
  // The pairs of a group (v as in uniform_chunks) into ceil(np / L) chunks
  // of at most L pairs each within the bound (bin_of[j]: pair j's chunk), or
  // false where this heuristic finds none: pairs by their largest row |w|,
  // largest first, each to the chunk with room where its largest row sum
  // ends lowest.
  bool pack_uniform(const std::vector<std::int64_t>& v, int L, std::vector<int>& bin_of) const {
    const int nb = (np + L - 1) / L;
    std::vector<int> order(std::size_t(np), 0), count(std::size_t(nb), 0);
    std::vector<std::int64_t> key(std::size_t(np), 0), load(std::size_t(nb) * 8, 0);
    bin_of.assign(std::size_t(np), -1);
    for (int j = 0; j < np; ++j) {
      order[std::size_t(j)] = j;
      const std::int64_t* vj = v.data() + std::size_t(j) * 8;
      key[std::size_t(j)] = *std::max_element(vj, vj + 8);
    }
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return key[std::size_t(a)] > key[std::size_t(b)]; });
    for (const int j : order) {
      const std::int64_t* vj = v.data() + std::size_t(j) * 8;
      int best = -1;
      std::int64_t best_top = kMaxChunkL1 + 1;
      for (int b = 0; b < nb; ++b) {
        if (count[std::size_t(b)] >= L) continue;
        const std::int64_t* lb = load.data() + std::size_t(b) * 8;
        std::int64_t top = 0;
        for (int l = 0; l < 8; ++l) top = std::max(top, lb[l] + vj[l]);
        if (top < best_top) {
          best = b;
          best_top = top;
        }
      }
      if (best < 0) return false;
      bin_of[std::size_t(j)] = best;
      ++count[std::size_t(best)];
      std::int64_t* lb = load.data() + std::size_t(best) * 8;
      for (int l = 0; l < 8; ++l) lb[l] += vj[l];
    }
    return true;
  }
  // Greedy chunks of each run of `rows` rows (see quad_end, group_end).
  void row_chunks(int rows, std::vector<int>& begin, std::vector<int>& end) {
    begin.push_back(0);
    std::vector<std::int64_t> l1(std::size_t(rows), 0);
    for (int q = 0; rows * q < out; ++q) {
      const int n = std::min(rows, out - rows * q);
      std::fill(l1.begin(), l1.end(), 0);
      const std::size_t first = end.size();
      for (int j = 0; j < np; ++j) {
        bool fits = true;
        for (int l = 0; l < n; ++l)
          fits = fits && l1[std::size_t(l)] + pair_l1(rows * q + l, j) <= kMaxChunkL1;
        if (!fits) {
          end.push_back(j);
          std::fill(l1.begin(), l1.end(), 0);
        }
        for (int l = 0; l < n; ++l) l1[std::size_t(l)] += pair_l1(rows * q + l, j);
      }
      end.push_back(np);
      max_chunks = std::max(max_chunks, end.size() - first);
      begin.push_back(static_cast<int>(end.size()));
    }
  }
  std::size_t index(int o, int i) const noexcept {
    return (std::size_t(o / 8) * std::size_t(np) + std::size_t(i / 2)) * 16 +
           std::size_t(2 * (o % 8) + (i % 2));
  }
  std::int16_t at(int o, int i) const noexcept { return w[index(o, i)]; }
  const std::int16_t* data() const noexcept { return w.data(); }
  // |W[o][2j]| + |W[o][2j+1]| (zero past in).
  std::int64_t pair_l1(int o, int j) const noexcept {
    return std::abs(std::int64_t(at(o, 2 * j))) + std::abs(std::int64_t(w[index(o, 2 * j) + 1]));
  }
};

// How the batched kernel holds a layer's exact running sums: two int32 parts
// (avx2::AccHL), float64 lanes (AccF64) or int64 lanes (Acc8). Chosen once
// per layer when the network is built; the results are the same.
enum class BlockSums { int32_parts, float64, int64 };

// The bit b at which the batched kernel may split a layer's sums into int32
// parts (avx2::AccHL), or 0 where it may not. shift: the requantising right
// shift s; chunks: PackedWeights::chunk_end.size(); bound: the largest
// |bias_acc| + 32768 sum |w| of a row, which bounds every partial sum S.
// Needs 1 <= s <= 31 (2^(s-1) fits int32), d < (chunks + 1) 2^b <= 2^30, and
// |hi| < bound / 2^b + chunks + 1 plus the requantising add's < 2^(31-b)
// below 2^31.
inline int hi_lo_split(int shift, std::size_t chunks, double bound) noexcept {
  if (shift < 1 || shift > 31) return 0;
  const int b = std::min(shift, 16);
  const double n = static_cast<double>(chunks);
  if ((n + 1) * std::ldexp(1.0, b) > std::ldexp(1.0, 30)) return 0;
  if (bound * std::ldexp(1.0, -b) + n + 2 + std::ldexp(1.0, 31 - b) >= std::ldexp(1.0, 31))
    return 0;
  return b;
}

inline std::int32_t load_pair(const std::int16_t* p) noexcept {
  std::int32_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// acc[8 (g0 + k) + l] = sum_i W[8 (g0 + k) + l][i] x[i] for k < G row groups.
// x holds 2 np elements (an odd tail lane meets a zero weight).
template <int G>
inline void gemv_groups(const PackedWeights& P, int g0, const std::int16_t* x,
                        std::int64_t* acc) noexcept {
#if defined(STAR_SIMD_SSE2)
  std::int64_t* dst = acc + 8 * g0;
  std::fill_n(dst, 8 * G, std::int64_t(0));
  for (int c0 = 0, c = 0; c0 < P.np; c0 = P.chunk_end[std::size_t(c++)]) {
    const int c1 = P.chunk_end[std::size_t(c)];
    __m128i A[2 * G];
    for (int k = 0; k < 2 * G; ++k) A[k] = _mm_setzero_si128();
    for (int j = c0; j < c1; ++j) {
      const __m128i a = _mm_set1_epi32(load_pair(x + 2 * j));
      for (int k = 0; k < 2 * G; ++k) {
        const std::int16_t* v =
            P.data() + (std::size_t(g0 + k / 2) * std::size_t(P.np) + std::size_t(j)) * 16 +
            8 * (k % 2);
        A[k] = _mm_add_epi32(
            A[k], _mm_madd_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(v)), a));
      }
    }
    for (int k = 0; k < 2 * G; ++k) {
      alignas(16) std::int32_t a32[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(a32), A[k]);
      for (int q = 0; q < 4; ++q) dst[4 * k + q] += a32[q];
    }
  }
#else
  for (int k = 0; k < G; ++k) {
    std::int64_t a[8] = {};
    const std::int16_t* wg = P.data() + std::size_t(g0 + k) * std::size_t(P.np) * 16;
    for (int j = 0; j < P.np; ++j) {
      const std::int32_t x0 = x[2 * j], x1 = x[2 * j + 1];
      for (int l = 0; l < 8; ++l)
        a[l] += std::int32_t(wg[16 * j + 2 * l]) * x0 + std::int32_t(wg[16 * j + 2 * l + 1]) * x1;
    }
    for (int l = 0; l < 8; ++l) acc[8 * (g0 + k) + l] = a[l];
  }
#endif
}

// y[o] = f(requantize(acc[o] + bias_acc[o], shift)), f = tanh_q15 (looked
// up) or identity.
inline void finish_rows(const std::int64_t* acc, const std::int64_t* bias_acc, int n, int shift,
                        bool tanh, std::int16_t* y) noexcept {
  const std::int16_t* table = tanh ? tanh_q15_table() : nullptr;
  for (int o = 0; o < n; ++o) {
    const std::int16_t z = requantize(acc[o] + bias_acc[o], shift);
    y[o] = table != nullptr ? tanh_q15_lookup(table, z) : z;
  }
}

// ---------------------------------------------------------------- batched path
//
// Eight samples at a time, one per int32 lane (AVX2, chosen at run time; see
// star/simd.hpp). A block holds feature pair j (features 2j, 2j+1) of the 8
// samples at elements 16 j + 2 s + t (sample s, t in {0, 1}), so one 256-bit
// load gives every sample's pair and vpmaddwd against the broadcast weight
// pair (w[2j], w[2j+1]) adds w[2j] x[2j] + w[2j+1] x[2j+1] to each sample's
// lane. The lanes add pair products only over a chunk of pairs whose weights
// prove the lane cannot overflow (PackedWeights::chunk_end), and are added
// to a running sum that cannot after each chunk (AccHL, AccF64 or Acc8).
// Weights are read once per block.

inline constexpr int kBlock = 8;
inline constexpr int kBlock512 = 16;  // the 512-bit kernels' block (star/kernels/int16_512.inc)

// One layer of a block network, as the batched kernels see it.
struct BlockLayer {
  const PackedWeights* w;
  const std::int64_t* bias_acc;
  int shift;
  bool tanh;
  BlockSums sums;
  int hi_lo;  // AccHL's split bit (sums == int32_parts)
};

#if defined(STAR_HAVE_X86_KERNELS)
}  // namespace detail
}  // namespace star

STAR_TARGET_BEGIN(STAR_TARGET_AVX2)
#define STAR_K_NS avx2
#define STAR_K_DP 0
#include "star/kernels/int16_256.inc"
#undef STAR_K_NS
#undef STAR_K_DP
STAR_TARGET_END

STAR_TARGET_BEGIN(STAR_TARGET_AVXVNNI)
#define STAR_K_NS avxvnni
#define STAR_K_DP 1
#include "star/kernels/int16_256.inc"
#undef STAR_K_NS
#undef STAR_K_DP
STAR_TARGET_END

STAR_TARGET_BEGIN(STAR_TARGET_AVX512VNNI)
#define STAR_K_NS vnni256
#define STAR_K_DP 2
#include "star/kernels/int16_256.inc"
#undef STAR_K_NS
#undef STAR_K_DP
STAR_TARGET_END

STAR_TARGET_BEGIN(STAR_TARGET_AVX512)
#define STAR_K_NS avx512
#define STAR_K_DP 0
#include "star/kernels/int16_512.inc"
#undef STAR_K_NS
#undef STAR_K_DP
STAR_TARGET_END

STAR_TARGET_BEGIN(STAR_TARGET_AVX512VNNI)
#define STAR_K_NS avx512vnni
#define STAR_K_DP 2
#include "star/kernels/int16_512.inc"
#undef STAR_K_NS
#undef STAR_K_DP
STAR_TARGET_END

namespace star {
namespace detail {
#endif

#if defined(STAR_HAVE_NEON_KERNELS)
// ---------------------------------------------------------------- NEON (AArch64)
//
// The batched kernel on 8 samples, two int32x4 lanes vectors per row. A block
// holds feature f of the 8 samples at elements 8 f + s (feature-major; an odd
// layer's padding feature meets a zero weight). Per feature pair, smlal by
// lane multiplies each sample's two features by the row's weight pair
// (loaded as 8 int16: 4 rows x 2) and adds them to exact int32 lane sums over
// the same chunks as the x86 kernels (PackedWeights::quad_end), carried into
// AccHL's two int32 parts (int16_256.inc) with the same arithmetic. The tanh
// is tanh_unit.hpp's: the coefficients by tbl, the rounding multiply by
// sqrdmulh ((2 x y + 2^15) >> 16 = (x y + 2^14) >> 15). Layers whose sums
// need float64 or int64 (Int16Mlp::block_sums) take the one-sample path.
namespace neon {

inline void fill_block(const std::int16_t* x, int m, int nin, std::int16_t* blk) noexcept {
  for (int f = 0; f < nin + (nin % 2); ++f) {
    for (int s = 0; s < kBlock; ++s) {
      blk[8 * f + s] = (s < m && f < nin) ? x[std::size_t(s) * std::size_t(nin) + std::size_t(f)]
                                          : std::int16_t(0);
    }
  }
}

// C_k's low bytes at [k][0..15], high bytes at [k][16..31] (vqtbl2q).
struct TanhTbl {
  alignas(16) std::uint8_t b[kTanhDegree + 1][32];
};
inline constexpr TanhTbl make_tanh_tbl() noexcept {
  TanhTbl t{};
  for (int k = 0; k <= kTanhDegree; ++k) {
    for (int i = 0; i < 16; ++i) {
      const auto c = static_cast<std::uint16_t>(kTanhCoef[k][i]);
      t.b[k][i] = static_cast<std::uint8_t>(c & 0xFF);
      t.b[k][16 + i] = static_cast<std::uint8_t>(c >> 8);
    }
  }
  return t;
}
inline constexpr TanhTbl kTanhTbl = make_tanh_tbl();

inline int16x8_t tanh_coef(int k, uint8x16_t idx) noexcept {
  uint8x16x2_t t;
  t.val[0] = vld1q_u8(kTanhTbl.b[k]);
  t.val[1] = vld1q_u8(kTanhTbl.b[k] + 16);
  return vreinterpretq_s16_u8(vqtbl2q_u8(t, idx));
}

// tanh_q15 of 8 int16 lanes, lane for lane the same as tanh_q15.
inline int16x8_t tanh_q15_s16(int16x8_t z) noexcept {
  const int16x8_t a = vqabsq_s16(z);  // |z|, -32768 -> 32767
  const uint16x8_t s = vshrq_n_u16(vreinterpretq_u16_s16(a), kTanhSegmentShift);
  // byte indices [s, s + 16] per lane: the coefficient's low and high byte
  const uint8x16_t idx =
      vreinterpretq_u8_u16(vorrq_u16(s, vshlq_n_u16(vaddq_u16(s, vdupq_n_u16(16)), 8)));
  const int16x8_t t = veorq_s16(vshlq_n_s16(a, 15 - kTanhSegmentShift + 1),
                                vdupq_n_s16(static_cast<std::int16_t>(-32768)));
  static_assert(kTanhDegree == 4, "the Horner steps below are written out for degree 4");
  int16x8_t p = tanh_coef(4, idx);
  p = vaddq_s16(tanh_coef(3, idx), vqrdmulhq_s16(t, p));
  p = vaddq_s16(tanh_coef(2, idx), vqrdmulhq_s16(t, p));
  p = vaddq_s16(tanh_coef(1, idx), vqrdmulhq_s16(t, p));
  p = vaddq_s16(tanh_coef(0, idx), vshrq_n_s16(vqrdmulhq_s16(t, p), kTanhExtraBits));
  return vbslq_s16(vcltzq_s16(z), vnegq_s16(p), p);
}

inline void tanh_q15_vec(const std::int16_t* z, std::size_t n, std::int16_t* y) noexcept {
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) vst1q_s16(y + i, tanh_q15_s16(vld1q_s16(z + i)));
  for (; i < n; ++i) y[i] = tanh_q15(z[i]);
}

// Rows o..o+3 (o % 4 == 0) for the 8 samples of a block (int32_parts layers).
inline void block_rows(const BlockLayer& L, int o, int rows, const std::int16_t* blk,
                       std::int16_t* nblk, std::int16_t* y, int ystride) noexcept {
  const PackedWeights& P = *L.w;
  const int32x4_t nb = vdupq_n_s32(-L.hi_lo), pb = vdupq_n_s32(L.hi_lo);
  int32x4_t lo[4][2], hi[4][2];
  for (int r = 0; r < 4; ++r) {
    const std::int64_t S0 = (r < rows ? L.bias_acc[o + r] : 0) + (std::int64_t(1) << (L.shift - 1));
    lo[r][0] = lo[r][1] = vdupq_n_s32(static_cast<std::int32_t>(static_cast<std::uint32_t>(S0)));
    hi[r][0] = hi[r][1] = vdupq_n_s32(static_cast<std::int32_t>(S0 >> L.hi_lo));
  }
  const std::int16_t* wp = P.data() + P.index(o, 0);
  const std::int16_t* xp = blk;
  const auto quad = std::size_t(o / 4);
  for (int c = P.quad_begin[quad]; c < P.quad_begin[quad + 1]; ++c) {
    const std::int16_t* xe = blk + 16 * std::size_t(P.quad_end[std::size_t(c)]);
    int32x4_t A[4][2];
    for (auto& a : A) a[0] = a[1] = vdupq_n_s32(0);
    for (; xp != xe; xp += 16, wp += 16) {
      const int16x8_t x0 = vld1q_s16(xp), x1 = vld1q_s16(xp + 8);
      const int16x8_t w = vld1q_s16(wp);  // rows o..o+3 x (feature 2j, 2j+1)
#define STAR_NEON_ROW(r)                                                \
  A[r][0] = vmlal_laneq_s16(A[r][0], vget_low_s16(x0), w, 2 * (r));     \
  A[r][1] = vmlal_high_laneq_s16(A[r][1], x0, w, 2 * (r));              \
  A[r][0] = vmlal_laneq_s16(A[r][0], vget_low_s16(x1), w, 2 * (r) + 1); \
  A[r][1] = vmlal_high_laneq_s16(A[r][1], x1, w, 2 * (r) + 1);
      STAR_NEON_ROW(0)
      STAR_NEON_ROW(1)
      STAR_NEON_ROW(2)
      STAR_NEON_ROW(3)
#undef STAR_NEON_ROW
    }
    for (int r = 0; r < 4; ++r) {
      for (int h = 0; h < 2; ++h) {
        lo[r][h] = vaddq_s32(lo[r][h], A[r][h]);
        hi[r][h] = vaddq_s32(hi[r][h], vshlq_s32(A[r][h], nb));
      }
    }
  }
  const int32x4_t nrest = vdupq_n_s32(-(L.shift - L.hi_lo));
  for (int r = 0; r < rows; ++r) {
    int16x4_t z[2];
    for (int h = 0; h < 2; ++h) {
      const int32x4_t d = vsubq_s32(lo[r][h], vshlq_s32(hi[r][h], pb));
      const int32x4_t dl = vreinterpretq_s32_u32(vshlq_u32(vreinterpretq_u32_s32(d), nb));
      z[h] = vqmovn_s32(vshlq_s32(vaddq_s32(hi[r][h], dl), nrest));
    }
    const int16x8_t v = vcombine_s16(z[0], z[1]);
    if (nblk != nullptr) {
      vst1q_s16(nblk + 8 * (o + r), v);
    } else {
      std::int16_t t[8];
      vst1q_s16(t, L.tanh ? tanh_q15_s16(v) : v);
      for (int s = 0; s < 8; ++s)
        y[std::size_t(s) * std::size_t(ystride) + std::size_t(o + r)] = t[s];
    }
  }
}

inline void layer_block(const BlockLayer& L, const std::int16_t* blk, std::int16_t* nblk,
                        std::int16_t* y, int ystride) noexcept {
  const int out = L.w->out;
  for (int o = 0; o < out; o += 4) block_rows(L, o, std::min(4, out - o), blk, nblk, y, ystride);
  if (L.tanh && nblk != nullptr) {
    for (int f = 0; f < out; ++f) vst1q_s16(nblk + 8 * f, tanh_q15_s16(vld1q_s16(nblk + 8 * f)));
  }
}

}  // namespace neon
#endif

// q[i] = quantize_input(x[i], frac) for i < n; false if any x[i] is NaN or
// inf (q is then unspecified).
inline bool quantize_floats(const float* x, std::size_t n, int frac, std::int16_t* q) noexcept {
#if defined(STAR_HAVE_AVX2_KERNELS)
  if (use_avx2()) return avx2::quantize_floats(x, n, frac, q);
#endif
  bool finite = true;
  for (std::size_t i = 0; i < n; ++i)
    finite &= (quantize_input(x[i], frac, q + i) == QuantizeResult::ok);
  return finite;
}

// One layer, one sample. x: 2 np int16 (the odd tail lane, if any, meets a
// zero weight); acc: scratch of 8 ng.
inline void layer_single(const PackedWeights& P, const std::int16_t* x, std::int64_t* acc,
                         const std::int64_t* bias_acc, int shift, bool tanh,
                         std::int16_t* y) noexcept {
#if defined(STAR_HAVE_X86_KERNELS)
  switch (active_kernel()) {
    case Kernel::scalar:
      break;
    case Kernel::avxvnni:
      avxvnni::layer_single(P, x, acc, bias_acc, shift, tanh, y);
      return;
    case Kernel::avx512vnni:
      vnni256::layer_single(P, x, acc, bias_acc, shift, tanh, y);
      return;
    default:  // avx2, avx512
      avx2::layer_single(P, x, acc, bias_acc, shift, tanh, y);
      return;
  }
#endif
  for_row_groups(P.ng,
                 [&](auto G, int g) { detail::gemv_groups<decltype(G)::value>(P, g, x, acc); });
  finish_rows(acc, bias_acc, P.out, shift, tanh, y);
}

}  // namespace detail
}  // namespace star
