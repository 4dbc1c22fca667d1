// The 256-bit int16 kernels (8-sample blocks, the one-sample kernel, the
// input quantiser and the vector tanh), included once per instruction set by
// star/int16_kernels.hpp inside that set's target region (star/simd.hpp).
// Before each inclusion:
//   STAR_K_NS  the namespace (star::detail::STAR_K_NS)
//   STAR_K_DP  the multiply-add: 0 vpmaddwd + vpaddd (AVX2), 1 AVX-VNNI's
//              vpdpwssd (VEX), 2 AVX-512 VNNI's vpdpwssd on ymm (EVEX; the
//              target also has AVX-512 VL, which the finishing code uses)
// No include guard: it is meant to be included several times.
namespace star::detail::STAR_K_NS {

inline __m256i load256(const std::int16_t* p) noexcept {
  return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
}
inline __m256i dp_i16(__m256i acc, __m256i a, __m256i b) noexcept {
#if STAR_K_DP == 2
  return _mm256_dpwssd_epi32(acc, a, b);
#elif STAR_K_DP == 1
  return _mm256_dpwssd_avx_epi32(acc, a, b);
#else
  return _mm256_add_epi32(acc, _mm256_madd_epi16(a, b));
#endif
}

// q[i] = quantize_input(x[i], frac) for i < n; false if any x[i] is NaN or
// inf (q is then unspecified). In float32, 8 lanes, with the same results as
// quantize_input's double arithmetic: x 2^frac is exact in float too (a power
// of two, frac >= 0) unless it overflows to inf, which clamps to 32767 as the
// double would; after the clamp |v| <= 2^15, so v + 0.5 is exact.
inline bool quantize_floats(const float* x, std::size_t n, int frac, std::int16_t* q) noexcept {
  static_assert(kMinFrac >= 0, "the float32 scaling is exact only for frac >= 0");
  std::size_t i = 0;
  const __m256 scale = _mm256_set1_ps(static_cast<float>(pow2(frac)));
  const __m256 lo = _mm256_set1_ps(-32768.0f), hi = _mm256_set1_ps(32767.0f),
               half = _mm256_set1_ps(0.5f), zero = _mm256_setzero_ps();
  __m256 ok = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
  for (; i + 8 <= n; i += 8) {
    const __m256 v = _mm256_loadu_ps(x + i);
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(_mm256_sub_ps(v, v), zero, _CMP_EQ_OQ));  // NaN, inf
    const __m256 t =
        _mm256_add_ps(_mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(v, scale), lo), hi), half);
    const __m256i k = _mm256_cvttps_epi32(_mm256_floor_ps(t));
    const __m128i p = _mm_packs_epi32(_mm256_castsi256_si128(k), _mm256_extracti128_si256(k, 1));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(q + i), p);
  }
  bool finite = _mm256_movemask_ps(ok) == 0xFF;
  for (; i < n; ++i) finite &= (quantize_input(x[i], frac, q + i) == QuantizeResult::ok);
  return finite;
}

// Fill a block from m <= kBlock rows of nin int16 features (rows past m
// become zeros): one gather per feature pair.
inline void fill_block(const std::int16_t* x, int m, int nin, std::int16_t* blk) noexcept {
  const int full = nin / 2;  // pairs with both features inside the row
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i idx = _mm256_mullo_epi32(lane, _mm256_set1_epi32(nin));
  const __m256i live = _mm256_cmpgt_epi32(_mm256_set1_epi32(m), lane);
  for (int j = 0; j < full; ++j) {
    // 4 bytes at x + s * nin + 2 j (int16 units, scale 2): features 2j, 2j+1 of row s.
    const __m256i v = _mm256_mask_i32gather_epi32(
        _mm256_setzero_si256(), reinterpret_cast<const int*>(x + 2 * j), idx, live, 2);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(blk + 16 * j), v);
  }
  if (nin % 2 != 0) {  // last feature alone; its pair partner meets a zero weight
    for (int s = 0; s < kBlock; ++s) {
      blk[16 * full + 2 * s] =
          s < m ? x[std::size_t(s) * std::size_t(nin) + std::size_t(nin - 1)] : std::int16_t(0);
      blk[16 * full + 2 * s + 1] = 0;
    }
  }
}

// Vector versions of the finishing arithmetic, lane for lane the same as
// requantize() (shift > 0).
inline __m256i srai_epi64_var(__m256i v, __m128i count) noexcept {
#if STAR_K_DP == 2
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
#if STAR_K_DP == 2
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
// The coefficients of tanh_unit.hpp as byte tables for vpshufb: for C_k,
// lo[k] holds the low and hi[k] the high bytes of the 16 segments' values,
// repeated in both 128-bit halves (vpshufb looks up within each half).
struct TanhBytes {
  alignas(32) std::uint8_t lo[kTanhDegree + 1][32];
  alignas(32) std::uint8_t hi[kTanhDegree + 1][32];
};
inline constexpr TanhBytes make_tanh_bytes() noexcept {
  TanhBytes b{};
  for (int k = 0; k <= kTanhDegree; ++k) {
    for (int i = 0; i < 32; ++i) {
      const auto c = static_cast<std::uint16_t>(kTanhCoef[k][i % kTanhSegments]);
      b.lo[k][i] = static_cast<std::uint8_t>(c & 0xFF);
      b.hi[k][i] = static_cast<std::uint8_t>(c >> 8);
    }
  }
  return b;
}
inline constexpr TanhBytes kTanhBytes = make_tanh_bytes();
static_assert(kTanhSegments == 16, "one vpshufb per coefficient byte needs 16 segments");

// C_k[s] for 16 lanes: il holds s in each lane's low byte (high byte 0x80, so
// vpshufb writes 0 there), ih holds s in the high byte (low byte 0x80).
inline __m256i tanh_coef(int k, __m256i il, __m256i ih) noexcept {
  const __m256i lo = _mm256_load_si256(reinterpret_cast<const __m256i*>(kTanhBytes.lo[k]));
  const __m256i hi = _mm256_load_si256(reinterpret_cast<const __m256i*>(kTanhBytes.hi[k]));
  return _mm256_or_si256(_mm256_shuffle_epi8(lo, il), _mm256_shuffle_epi8(hi, ih));
}

// tanh_q15 of 16 int16 lanes, lane for lane the same as tanh_q15 (the int16
// arithmetic of tanh_unit.hpp is the lanes' own: vpmulhrsw, vpaddw, vpsraw).
inline __m256i tanh_q15_epi16(__m256i z) noexcept {
  // |z| clamped to 32767 (vpabsw leaves -32768 as 0x8000, 32768 unsigned).
  const __m256i a = _mm256_min_epu16(_mm256_abs_epi16(z), _mm256_set1_epi16(32767));
  const __m256i s = _mm256_srli_epi16(a, kTanhSegmentShift);
  const __m256i il = _mm256_or_si256(s, _mm256_set1_epi16(static_cast<short>(0x8000)));
  const __m256i ih = _mm256_or_si256(_mm256_slli_epi16(s, 8), _mm256_set1_epi16(0x0080));
  // ((a & 2047) << 5) - 2^15: the shift drops the segment bits, the xor subtracts 2^15.
  const __m256i t = _mm256_xor_si256(_mm256_slli_epi16(a, 15 - kTanhSegmentShift + 1),
                                     _mm256_set1_epi16(static_cast<short>(0x8000)));
  static_assert(kTanhDegree == 4, "the Horner steps below are written out for degree 4");
  __m256i p = tanh_coef(4, il, ih);
  p = _mm256_add_epi16(tanh_coef(3, il, ih), _mm256_mulhrs_epi16(t, p));
  p = _mm256_add_epi16(tanh_coef(2, il, ih), _mm256_mulhrs_epi16(t, p));
  p = _mm256_add_epi16(tanh_coef(1, il, ih), _mm256_mulhrs_epi16(t, p));
  p = _mm256_add_epi16(tanh_coef(0, il, ih),
                       _mm256_srai_epi16(_mm256_mulhrs_epi16(t, p), kTanhExtraBits));
  return _mm256_sign_epi16(p, z);  // z = 0 gives 0 = tanh(0)
}

// y[i] = tanh_q15(z[i]) for i < n through tanh_q15_epi16 (z == y allowed):
// the single-sample path's tanh, and the tests' view of the vector one.
inline void tanh_q15_vec(const std::int16_t* z, std::size_t n, std::int16_t* y) noexcept {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(z + i));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(y + i), tanh_q15_epi16(v));
  }
  if (i == n) return;
  alignas(32) std::int16_t t[16] = {};
  std::copy_n(z + i, n - i, t);
  _mm256_store_si256(reinterpret_cast<__m256i*>(t),
                     tanh_q15_epi16(_mm256_load_si256(reinterpret_cast<const __m256i*>(t))));
  std::copy_n(t, n - i, y + i);
}

// The exact sums of one row for the 8 samples of a block, as int64 lanes.
struct Acc8 {
  __m256i t0, t1;
  void reset(std::int64_t bias) noexcept { t0 = t1 = _mm256_set1_epi64x(bias); }
  void add(__m256i a) noexcept {  // += 8 int32 lanes
    t0 = _mm256_add_epi64(t0, _mm256_cvtepi32_epi64(_mm256_castsi256_si128(a)));
    t1 = _mm256_add_epi64(t1, _mm256_cvtepi32_epi64(_mm256_extracti128_si256(a, 1)));
  }
  // sat16((t + 2^(s-1)) >> s) as 8 int32 lanes, s >= 1.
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
};

// gemv_groups with AVX2: G groups of 8 rows in int32 lanes, per chunk.
template <int G>
inline void gemv_groups(const PackedWeights& P, int g0, const std::int16_t* x,
                        std::int64_t* acc) noexcept {
  Acc8 T[G];
  STAR_UNROLL
  for (int k = 0; k < G; ++k) T[k].reset(0);
  for (int c0 = 0, c = 0; c0 < P.np; c0 = P.chunk_end[std::size_t(c++)]) {
    const int c1 = P.chunk_end[std::size_t(c)];
    __m256i A[G];
    STAR_UNROLL
    for (int k = 0; k < G; ++k) A[k] = _mm256_setzero_si256();
    for (int j = c0; j < c1; ++j) {
      const __m256i a = _mm256_set1_epi32(load_pair(x + 2 * j));
      STAR_UNROLL
      for (int k = 0; k < G; ++k) {
        const __m256i v =
            load256(P.data() + (std::size_t(g0 + k) * std::size_t(P.np) + std::size_t(j)) * 16);
        A[k] = dp_i16(A[k], v, a);
      }
    }
    STAR_UNROLL
    for (int k = 0; k < G; ++k) T[k].add(A[k]);
  }
  STAR_UNROLL
  for (int k = 0; k < G; ++k) T[k].store(acc + 8 * (g0 + k));
}

inline void layer_single(const PackedWeights& P, const std::int16_t* x, std::int64_t* acc,
                         const std::int64_t* bias_acc, int shift, bool tanh,
                         std::int16_t* y) noexcept {
  for_row_groups(P.ng,
                 [&](auto G, int g) { STAR_K_NS::gemv_groups<decltype(G)::value>(P, g, x, acc); });
  // Requantise as scalar code (64-bit shifts and clamps have no AVX2 form),
  // then the vector tanh, 16 rows at a time.
  finish_rows(acc, bias_acc, P.out, shift, false, y);
  if (tanh) tanh_q15_vec(y, std::size_t(P.out), y);
}

// The peak-rate probe's work: `steps` rounds of kBurstChains independent
// multiply-add chains (int32, wrapping) in registers, 16 MACs each. Each
// chain multiplies its own accumulator, a += madd(a, w), so 11 live vectors
// fit the 16 registers (a separate input per chain made GCC spill them to
// the stack, which halved the measured peak on a Zen 3 core), and 10 chains
// of 4 cycles' latency are enough for two multiply-adds a cycle. Returns a
// value that depends on every chain, so none is optimised away.
inline constexpr int kBurstChains = 10;
inline std::int32_t madd_burst(long steps) noexcept {
  // Named variables, not an array: GCC 12 keeps an unrolled array's elements
  // on the stack between iterations.
  __m256i a0 = _mm256_set1_epi16(1), a1 = _mm256_set1_epi16(2), a2 = _mm256_set1_epi16(3),
          a3 = _mm256_set1_epi16(4), a4 = _mm256_set1_epi16(5), a5 = _mm256_set1_epi16(6),
          a6 = _mm256_set1_epi16(7), a7 = _mm256_set1_epi16(8), a8 = _mm256_set1_epi16(9),
          a9 = _mm256_set1_epi16(10);
  __m256i w = _mm256_set1_epi16(3);
  for (long i = 0; i < steps; ++i) {
    a0 = dp_i16(a0, a0, w);
    a1 = dp_i16(a1, a1, w);
    a2 = dp_i16(a2, a2, w);
    a3 = dp_i16(a3, a3, w);
    a4 = dp_i16(a4, a4, w);
    a5 = dp_i16(a5, a5, w);
    a6 = dp_i16(a6, a6, w);
    a7 = dp_i16(a7, a7, w);
    a8 = dp_i16(a8, a8, w);
    a9 = dp_i16(a9, a9, w);
    __asm__ volatile("" : "+x"(w));
  }
  const __m256i s =
      _mm256_add_epi32(_mm256_add_epi32(_mm256_add_epi32(a0, a1), _mm256_add_epi32(a2, a3)),
                       _mm256_add_epi32(_mm256_add_epi32(a4, a5), _mm256_add_epi32(a6, a7)));
  const __m256i t = _mm256_add_epi32(a8, a9);
  return _mm256_extract_epi32(_mm256_add_epi32(s, t), 0);
}

// The same sums in float64 lanes, for a layer whose every partial sum is an
// integer below 2^52 in magnitude (BlockLayer::f64, decided by Int16Mlp with
// a 2x margin under float64's 2^53): then every addition is exact, and
// requantising is sat16(floor(t 2^-s + h)), h = 1/2 for s > 0 and 0
// otherwise, one FMA, a floor and a clamp (|t| + 2^(s-1) < 2^52 keeps the FMA
// exact; for s <= 0 a product past 2^53 saturates either way).
struct AccF64 {
  __m256d t0, t1;
  void reset(std::int64_t bias) noexcept { t0 = t1 = _mm256_set1_pd(static_cast<double>(bias)); }
  void add(__m256i a) noexcept {  // += 8 int32 lanes
    t0 = _mm256_add_pd(t0, _mm256_cvtepi32_pd(_mm256_castsi256_si128(a)));
    t1 = _mm256_add_pd(t1, _mm256_cvtepi32_pd(_mm256_extracti128_si256(a, 1)));
  }
  __m256i requantize(__m256d scale, __m256d h) const noexcept {
    const __m256d lo = _mm256_set1_pd(kInt16Min), hi = _mm256_set1_pd(kInt16Max);
    auto q = [&](__m256d t) {
      const __m256d f = _mm256_floor_pd(_mm256_fmadd_pd(t, scale, h));
      return _mm256_cvttpd_epi32(_mm256_max_pd(_mm256_min_pd(f, hi), lo));
    };
    return _mm256_set_m128i(q(t1), q(t0));
  }
};

// The same sums as two int32 parts, for a layer where hi_lo_split() allows
// it (every trained actor's hidden layers). After each chunk, whose sum c is
// exact in its int32 lanes, lo += c (wrapping: lo = S mod 2^32) and
// hi += c >> b (floor). Each floor loses less than 1, so with n chunks
// S = hi 2^b + d, 0 <= d < (n + 1) 2^b, and d = (lo - hi 2^b) mod 2^32
// exactly while (n + 1) 2^b <= 2^30. S starts at bias + 2^(s-1) (the
// rounding half), so requantising stays in int32:
//   floor(S / 2^s) = (hi + (d >> b)) >> (s - b),
// and packs_epi32 saturates to int16. Per chunk this costs 3 integer
// operations per 8 lanes, against 5 (two of them conversions) for AccF64.
//
// The shifts take their count from a vector (vpsravd and kin), not from an
// xmm register's low quadword (vpsrad ymm, ymm, xmm): the latter is 2 uops on
// Intel cores (1 on Zen), the former 1 everywhere, and the shift is on the
// hot path once per chunk and row.
struct AccHL {
  __m256i lo, hi;
  __m256i b;
  void reset(std::int64_t bias, int bits) noexcept {
    lo = _mm256_set1_epi32(static_cast<std::int32_t>(static_cast<std::uint32_t>(bias)));
    hi = _mm256_set1_epi32(static_cast<std::int32_t>(bias >> bits));
    b = _mm256_set1_epi32(bits);
  }
  void add(__m256i a) noexcept {  // += 8 int32 lanes
    lo = _mm256_add_epi32(lo, a);
    hi = _mm256_add_epi32(hi, _mm256_srav_epi32(a, b));
  }
  // floor(S / 2^s) in 8 int32 lanes, not yet saturated; rest = s - b. The
  // caller starts S at bias + 2^(s-1), so this is the requantised sum.
  __m256i requantize(__m128i rest) const noexcept {
    const __m256i d = _mm256_sub_epi32(lo, _mm256_sllv_epi32(hi, b));
    return _mm256_sra_epi32(_mm256_add_epi32(hi, _mm256_srlv_epi32(d, b)), rest);
  }
};

// One chunk of rows o..o+3 for the 8 samples of a block: T[r] += the int32
// lane sums of madd(x pair j, w[o + r] pair j) over the chunk's pairs
// [xp, xe) (at least one). wp: row o's weight pair at the chunk's first
// pair; rows o..o+3 lie in one group of 8, so row r's pair is wp + 2 r and
// the next pair 16 elements on. Returns with xp = xe and wp past the chunk.
// Inline assembly, not intrinsics: from intrinsics GCC 12 made this loop
// copy every accumulator once per step (vpaddd into the product's register,
// then a move back) and spill some accumulators and running sums around it,
// about 5 instructions more per 4 multiply-adds; the kernel ran 1.1-1.4x
// faster in assembly (K = 22 .. 413, a Zen 3 core). The chunk's sums go
// to a0..a3; its first pair initialises them, so nothing needs zeroing.
// The loop reads a run of memory whose length is known only at run time, so
// the statements declare a "memory" clobber (clang refuses the unsized-array
// memory operand GCC accepts; the two measured the same).
//
// With VNNI (STAR_K_DP 1 or 2) the same loop with vpdpwssd, which
// accumulates in place (from intrinsics GCC 12 copied and spilled the
// accumulators here too); the sums are zeroed first. AVX-VNNI's form is the
// VEX one, which the assembler writes only when told ({vex}): the EVEX one
// would need AVX-512 VL.
#if STAR_K_DP != 0
#if STAR_K_DP == 1
#define STAR_VPDPWSSD "%{vex%} vpdpwssd "
#else
#define STAR_VPDPWSSD "vpdpwssd "
#endif
#define STAR_CHUNK_MADD4_ASM                       \
  "vpxor %[a0], %[a0], %[a0]\n\t"                  \
  "vpxor %[a1], %[a1], %[a1]\n\t"                  \
  "vpxor %[a2], %[a2], %[a2]\n\t"                  \
  "vpxor %[a3], %[a3], %[a3]\n"                    \
  "1:\n\t"                                         \
  "vmovdqu (%[xp]), %[x]\n\t"                      \
  "vpbroadcastd (%[wp]), %[t]\n\t" STAR_VPDPWSSD   \
  "%[t], %[x], %[a0]\n\t"                          \
  "vpbroadcastd 4(%[wp]), %[t]\n\t" STAR_VPDPWSSD  \
  "%[t], %[x], %[a1]\n\t"                          \
  "vpbroadcastd 8(%[wp]), %[t]\n\t" STAR_VPDPWSSD  \
  "%[t], %[x], %[a2]\n\t"                          \
  "vpbroadcastd 12(%[wp]), %[t]\n\t" STAR_VPDPWSSD \
  "%[t], %[x], %[a3]\n\t"                          \
  "add $32, %[xp]\n\t"                             \
  "add $32, %[wp]\n\t"                             \
  "cmp %[xe], %[xp]\n\t"                           \
  "jne 1b\n\t"
#else
#define STAR_CHUNK_MADD4_ASM          \
  "vmovdqu (%[xp]), %[x]\n\t"         \
  "vpbroadcastd (%[wp]), %[a0]\n\t"   \
  "vpmaddwd %[x], %[a0], %[a0]\n\t"   \
  "vpbroadcastd 4(%[wp]), %[a1]\n\t"  \
  "vpmaddwd %[x], %[a1], %[a1]\n\t"   \
  "vpbroadcastd 8(%[wp]), %[a2]\n\t"  \
  "vpmaddwd %[x], %[a2], %[a2]\n\t"   \
  "vpbroadcastd 12(%[wp]), %[a3]\n\t" \
  "vpmaddwd %[x], %[a3], %[a3]\n\t"   \
  "add $32, %[xp]\n\t"                \
  "add $32, %[wp]\n\t"                \
  "cmp %[xe], %[xp]\n\t"              \
  "je 2f\n"                           \
  "1:\n\t"                            \
  "vmovdqu (%[xp]), %[x]\n\t"         \
  "vpbroadcastd (%[wp]), %[t]\n\t"    \
  "vpmaddwd %[x], %[t], %[t]\n\t"     \
  "vpaddd %[t], %[a0], %[a0]\n\t"     \
  "vpbroadcastd 4(%[wp]), %[t]\n\t"   \
  "vpmaddwd %[x], %[t], %[t]\n\t"     \
  "vpaddd %[t], %[a1], %[a1]\n\t"     \
  "vpbroadcastd 8(%[wp]), %[t]\n\t"   \
  "vpmaddwd %[x], %[t], %[t]\n\t"     \
  "vpaddd %[t], %[a2], %[a2]\n\t"     \
  "vpbroadcastd 12(%[wp]), %[t]\n\t"  \
  "vpmaddwd %[x], %[t], %[t]\n\t"     \
  "vpaddd %[t], %[a3], %[a3]\n\t"     \
  "add $32, %[xp]\n\t"                \
  "add $32, %[wp]\n\t"                \
  "cmp %[xe], %[xp]\n\t"              \
  "jne 1b\n"                          \
  "2:\n\t"

#endif

template <class Acc>
inline void add_chunk4(const std::int16_t*& xp, const std::int16_t* xe, const std::int16_t*& wp,
                       Acc T[4]) noexcept {
  __m256i x, t, a0, a1, a2, a3;
  if constexpr (std::is_same_v<Acc, AccHL>) {
    // AccHL::add of the four rows in the same block (from C++, GCC 12 kept
    // register copies and a spill here too): lo += a, hi += a >> b. On local
    // copies: with T's members as operands GCC stored T on every chunk.
    __m256i l0 = T[0].lo, l1 = T[1].lo, l2 = T[2].lo, l3 = T[3].lo;
    __m256i h0 = T[0].hi, h1 = T[1].hi, h2 = T[2].hi, h3 = T[3].hi;
    __asm__(
        STAR_CHUNK_MADD4_ASM
        "vpaddd %[a0], %[l0], %[l0]\n\t"
        "vpsravd %[b], %[a0], %[a0]\n\t"
        "vpaddd %[a0], %[h0], %[h0]\n\t"
        "vpaddd %[a1], %[l1], %[l1]\n\t"
        "vpsravd %[b], %[a1], %[a1]\n\t"
        "vpaddd %[a1], %[h1], %[h1]\n\t"
        "vpaddd %[a2], %[l2], %[l2]\n\t"
        "vpsravd %[b], %[a2], %[a2]\n\t"
        "vpaddd %[a2], %[h2], %[h2]\n\t"
        "vpaddd %[a3], %[l3], %[l3]\n\t"
        "vpsravd %[b], %[a3], %[a3]\n\t"
        "vpaddd %[a3], %[h3], %[h3]"
        : [l0] "+x"(l0), [l1] "+x"(l1), [l2] "+x"(l2), [l3] "+x"(l3), [h0] "+x"(h0), [h1] "+x"(h1),
          [h2] "+x"(h2), [h3] "+x"(h3), [a0] "=&x"(a0), [a1] "=&x"(a1), [a2] "=&x"(a2),
          [a3] "=&x"(a3), [x] "=&x"(x), [t] "=&x"(t), [xp] "+r"(xp), [wp] "+r"(wp)
        : [xe] "r"(xe), [b] "x"(T[0].b)
        : "cc", "memory");
    T[0].lo = l0;
    T[1].lo = l1;
    T[2].lo = l2;
    T[3].lo = l3;
    T[0].hi = h0;
    T[1].hi = h1;
    T[2].hi = h2;
    T[3].hi = h3;
  } else {
    __asm__(STAR_CHUNK_MADD4_ASM
            : [a0] "=&x"(a0), [a1] "=&x"(a1), [a2] "=&x"(a2), [a3] "=&x"(a3), [x] "=&x"(x),
              [t] "=&x"(t), [xp] "+r"(xp), [wp] "+r"(wp)
            : [xe] "r"(xe)
            : "cc", "memory");
    T[0].add(a0);
    T[1].add(a1);
    T[2].add(a2);
    T[3].add(a3);
  }
}
#undef STAR_CHUNK_MADD4_ASM
#if defined(STAR_VPDPWSSD)
#undef STAR_VPDPWSSD
#endif

// Rows o..o+3 (o % 4 == 0) of a layer for the 8 samples of a block, of
// which the first `rows` count: to the next layer's block (nblk) or, for the
// last layer, to y[s * ystride + o + r] (all four: ystride >= o + 4). Rows
// past the layer's last are the zero rows that pad its last group of 8
// (PackedWeights). Forced inline: called once per 4 rows, and as a call (GCC
// 12's choice in the portable build) the kernel ran 4-6% slower.
template <class Acc>
[[gnu::always_inline]] inline void block_rows(const BlockLayer& L, int o, int rows,
                                              const std::int16_t* blk, std::int16_t* nblk,
                                              std::int16_t* y, int ystride) noexcept {
  const PackedWeights& P = *L.w;
  Acc T[4];
  STAR_UNROLL
  for (int r = 0; r < 4; ++r) {
    const std::int64_t bias = r < rows ? L.bias_acc[o + r] : 0;
    if constexpr (std::is_same_v<Acc, AccHL>) {
      T[r].reset(bias + (std::int64_t(1) << (L.shift - 1)), L.hi_lo);  // + the rounding half
    } else {
      T[r].reset(bias);
    }
  }
  // Each chunk leaves xp and wp at the next one's first pair.
  const std::int16_t* xp = blk;
  const std::int16_t* wp = P.data() + P.index(o, 0);
  // The chunks of these 4 rows (PackedWeights::quad_end).
  const auto quad = std::size_t(o / 4);
  for (int c = P.quad_begin[quad]; c < P.quad_begin[quad + 1]; ++c)
    add_chunk4(xp, blk + 16 * std::size_t(P.quad_end[std::size_t(c)]), wp, T);
  // Requantise: Z[r] = 8 int32 lanes, one per sample.
  __m256i Z[4];
  if constexpr (std::is_same_v<Acc, AccHL>) {
    const __m128i rest = _mm_cvtsi32_si128(L.shift - L.hi_lo);
    STAR_UNROLL
    for (int r = 0; r < 4; ++r) Z[r] = T[r].requantize(rest);  // saturated below
  } else if constexpr (std::is_same_v<Acc, AccF64>) {
    const __m256d scale = _mm256_set1_pd(std::ldexp(1.0, -L.shift));
    const __m256d h = _mm256_set1_pd(L.shift > 0 ? 0.5 : 0.0);
    STAR_UNROLL
    for (int r = 0; r < 4; ++r) Z[r] = T[r].requantize(scale, h);
  } else if (L.shift > 0) {
    const __m128i cnt = _mm_cvtsi32_si128(L.shift);
    const std::int64_t half = std::int64_t(1) << (L.shift - 1);
    STAR_UNROLL
    for (int r = 0; r < 4; ++r) Z[r] = T[r].requantize(cnt, half);
  } else {
    STAR_UNROLL
    for (int r = 0; r < 4; ++r) {
      std::int64_t t[8];
      alignas(32) std::int32_t z[8];
      T[r].store(t);
      for (int l = 0; l < 8; ++l) z[l] = requantize(t[l], L.shift);
      Z[r] = _mm256_load_si256(reinterpret_cast<const __m256i*>(z));
    }
  }
  // Rows (o + r, o + r + 1) as int16 lanes [z_r(s0), z_r+1(s0), z_r(s1), ...]:
  // packs saturates (sat16; AccHL's Z may lie outside int16) and gives, per
  // 128-bit half, the two rows of 4 samples one after the other; the byte
  // shuffle interleaves them. A pair of padding rows is left zero.
  const __m256i inter = _mm256_setr_epi8(0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15, 0, 1,
                                         8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15);
  __m256i v[2] = {_mm256_setzero_si256(), _mm256_setzero_si256()};
  STAR_UNROLL
  for (int p = 0; p < 2; ++p) {
    if (2 * p >= rows) break;
    v[p] = _mm256_shuffle_epi8(_mm256_packs_epi32(Z[2 * p], Z[2 * p + 1]), inter);
    // Hidden layers' tanh: one pass in layer_block. (Int16Mlp's last layer is linear.)
    if (L.tanh && nblk == nullptr) v[p] = tanh_q15_epi16(v[p]);
  }
  if (nblk != nullptr) {
    // Feature pairs (o / 2, o / 2 + 1) of the next block; a padding row meets
    // a zero weight there.
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(nblk + 8 * o), v[0]);
    if (rows > 2) _mm256_storeu_si256(reinterpret_cast<__m256i*>(nblk + 8 * o + 16), v[1]);
  } else {
    // Rows o..o+3 of each sample, 8 bytes (ystride leaves room for them):
    // a holds samples 0, 1 | 4, 5 and b samples 2, 3 | 6, 7.
    const __m256i a = _mm256_unpacklo_epi32(v[0], v[1]);
    const __m256i b = _mm256_unpackhi_epi32(v[0], v[1]);
    const __m128i q[4] = {_mm256_castsi256_si128(a), _mm256_castsi256_si128(b),
                          _mm256_extracti128_si256(a, 1), _mm256_extracti128_si256(b, 1)};
    STAR_UNROLL
    for (int k = 0; k < 4; ++k) {
      std::int16_t* ys = y + std::size_t(2 * k) * std::size_t(ystride) + std::size_t(o);
      _mm_storel_epi64(reinterpret_cast<__m128i*>(ys), q[k]);
      _mm_storel_epi64(reinterpret_cast<__m128i*>(ys + ystride), _mm_unpackhi_epi64(q[k], q[k]));
    }
  }
}

// One layer for the 8 samples of a block, 4 rows at a time: 4 int32 chunk
// sums and 8 running-sum vectors (int32 parts, float64 or int64) stay in the
// 16 vector registers. The last layer (nblk null) writes y with a row stride
// ystride of at least out rounded up to a multiple of 4.
inline void layer_block(const BlockLayer& L, const std::int16_t* blk, std::int16_t* nblk,
                        std::int16_t* y, int ystride) noexcept {
  const int out = L.w->out;
  for (int o = 0; o < out; o += 4) {
    const int rows = std::min(4, out - o);
    switch (L.sums) {
      case BlockSums::int32_parts:
        block_rows<AccHL>(L, o, rows, blk, nblk, y, ystride);
        break;
      case BlockSums::float64:
        block_rows<AccF64>(L, o, rows, blk, nblk, y, ystride);
        break;
      case BlockSums::int64:
        block_rows<Acc8>(L, o, rows, blk, nblk, y, ystride);
        break;
    }
  }
  // The tanh of the whole layer in one pass over the next block, one vector per
  // row pair: interleaved with the multiply-adds (after each group of 4 rows)
  // the kernel ran 1-5% slower (K = 413 .. 22, a Zen 3 core), its long
  // dependency chain waiting among them.
  if (L.tanh && nblk != nullptr) {
    for (int k = 0; k < num_pairs(out); ++k) {
      auto* q = reinterpret_cast<__m256i*>(nblk + 16 * k);
      _mm256_storeu_si256(q, tanh_q15_epi16(_mm256_loadu_si256(q)));
    }
  }
}

}  // namespace star::detail::STAR_K_NS
