// The 512-bit batched int16 kernel (AVX-512 F/BW/DQ/VL), included once per
// instruction set by star/int16_kernels.hpp inside that set's target region
// (star/simd.hpp). Before each inclusion:
//   STAR_K_NS  the namespace (star::detail::STAR_K_NS)
//   STAR_K_DP  the multiply-add: 0 vpmaddwd + vpaddd, 2 AVX-512 VNNI's vpdpwssd
// No include guard: it is meant to be included several times.
//
// The 8-sample kernel of int16_256.inc on twice the lanes: 16 samples, one per
// int32 lane of a zmm register. A block holds feature pair j of the 16
// samples at elements 32 j + 2 s + t, so one 512-bit load gives every
// sample's pair and one vpdpwssd against the broadcast weight pair adds the
// pair's products to each sample's lane. Eight rows (a whole row group of
// PackedWeights) at a time: 8 chunk sums and 16 running-sum vectors stay in
// the 32 registers. The chunks are the row group's own
// (PackedWeights::group_end), so a chunk's lane sums are exact in int32, and
// the running sums are those of int16_256.inc (AccHL, AccF64, Acc8), lane for
// lane the same arithmetic. The tanh is tanh_unit.hpp's int16 arithmetic on
// 32 lanes, its coefficients looked up with vpermw.
namespace star::detail::STAR_K_NS {

inline __m512i load512(const std::int16_t* p) noexcept { return _mm512_loadu_si512(p); }

inline __m512i dp_i16(__m512i acc, __m512i a, __m512i b) noexcept {
#if STAR_K_DP == 2
  return _mm512_dpwssd_epi32(acc, a, b);
#else
  return _mm512_add_epi32(acc, _mm512_madd_epi16(a, b));
#endif
}

// Fill a block from m <= 16 rows of nin int16 features (rows past m become
// zeros): one gather per feature pair.
inline void fill_block(const std::int16_t* x, int m, int nin, std::int16_t* blk) noexcept {
  const int full = nin / 2;
  const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m512i idx = _mm512_mullo_epi32(lane, _mm512_set1_epi32(nin));
  const auto live = static_cast<__mmask16>(m >= 16 ? 0xFFFFu : (1u << m) - 1u);
  for (int j = 0; j < full; ++j) {
    const __m512i v = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), live, idx,
                                                  reinterpret_cast<const int*>(x + 2 * j), 2);
    _mm512_storeu_si512(blk + 32 * j, v);
  }
  if (nin % 2 != 0) {
    for (int s = 0; s < 16; ++s) {
      blk[32 * full + 2 * s] =
          s < m ? x[std::size_t(s) * std::size_t(nin) + std::size_t(nin - 1)] : std::int16_t(0);
      blk[32 * full + 2 * s + 1] = 0;
    }
  }
}

// C_k of tanh_unit.hpp, words 0..15 (vpermw reads index & 31; 16..31 unused).
struct TanhWords {
  alignas(64) std::int16_t c[kTanhDegree + 1][32];
};
inline constexpr TanhWords make_tanh_words() noexcept {
  TanhWords t{};
  for (int k = 0; k <= kTanhDegree; ++k) {
    for (int i = 0; i < 32; ++i) t.c[k][i] = kTanhCoef[k][i % kTanhSegments];
  }
  return t;
}
inline constexpr TanhWords kTanhWords = make_tanh_words();

// tanh_q15 of 32 int16 lanes, lane for lane the same as tanh_q15.
inline __m512i tanh_q15_epi16(__m512i z) noexcept {
  const __m512i a = _mm512_min_epu16(_mm512_abs_epi16(z), _mm512_set1_epi16(32767));
  const __m512i s = _mm512_srli_epi16(a, kTanhSegmentShift);
  const __m512i t = _mm512_xor_si512(_mm512_slli_epi16(a, 15 - kTanhSegmentShift + 1),
                                     _mm512_set1_epi16(static_cast<short>(0x8000)));
  static_assert(kTanhDegree == 4, "the Horner steps below are written out for degree 4");
  auto coef = [&](int k) {
    return _mm512_permutexvar_epi16(s, _mm512_load_si512(kTanhWords.c[k]));
  };
  __m512i p = coef(4);
  p = _mm512_add_epi16(coef(3), _mm512_mulhrs_epi16(t, p));
  p = _mm512_add_epi16(coef(2), _mm512_mulhrs_epi16(t, p));
  p = _mm512_add_epi16(coef(1), _mm512_mulhrs_epi16(t, p));
  p = _mm512_add_epi16(coef(0), _mm512_srai_epi16(_mm512_mulhrs_epi16(t, p), kTanhExtraBits));
  // sign(z) p: negate the lanes where z < 0 (tanh_q15 returns -y there)
  return _mm512_mask_sub_epi16(p, _mm512_movepi16_mask(z), _mm512_setzero_si512(), p);
}

// y[i] = tanh_q15(z[i]) for i < n through tanh_q15_epi16 (the tests' view).
inline void tanh_q15_vec(const std::int16_t* z, std::size_t n, std::int16_t* y) noexcept {
  std::size_t i = 0;
  for (; i + 32 <= n; i += 32) _mm512_storeu_si512(y + i, tanh_q15_epi16(load512(z + i)));
  if (i == n) return;
  const auto k = static_cast<__mmask32>((1ull << (n - i)) - 1ull);
  const __m512i v = _mm512_maskz_loadu_epi16(k, z + i);
  _mm512_mask_storeu_epi16(y + i, k, tanh_q15_epi16(v));
}

// The running sums (see int16_256.inc), 16 lanes.
// (The shift counts from a vector, as there: vpsravd is 1 uop, vpsrad zmm,
// zmm, xmm 2 on Intel cores.)
struct AccHL {
  __m512i lo, hi;
  __m512i b;
  void reset(std::int64_t bias, int bits) noexcept {
    lo = _mm512_set1_epi32(static_cast<std::int32_t>(static_cast<std::uint32_t>(bias)));
    hi = _mm512_set1_epi32(static_cast<std::int32_t>(bias >> bits));
    b = _mm512_set1_epi32(bits);
  }
  void add(__m512i a) noexcept {
    lo = _mm512_add_epi32(lo, a);
    hi = _mm512_add_epi32(hi, _mm512_srav_epi32(a, b));
  }
  __m512i requantize(__m128i rest) const noexcept {
    const __m512i d = _mm512_sub_epi32(lo, _mm512_sllv_epi32(hi, b));
    return _mm512_sra_epi32(_mm512_add_epi32(hi, _mm512_srlv_epi32(d, b)), rest);
  }
};

struct AccF64 {
  __m512d t0, t1;
  void reset(std::int64_t bias) noexcept { t0 = t1 = _mm512_set1_pd(static_cast<double>(bias)); }
  void add(__m512i a) noexcept {
    t0 = _mm512_add_pd(t0, _mm512_cvtepi32_pd(_mm512_castsi512_si256(a)));
    t1 = _mm512_add_pd(t1, _mm512_cvtepi32_pd(_mm512_extracti64x4_epi64(a, 1)));
  }
  __m512i requantize(__m512d scale, __m512d h) const noexcept {
    const __m512d lo = _mm512_set1_pd(kInt16Min), hi = _mm512_set1_pd(kInt16Max);
    auto q = [&](__m512d t) {
      const __m512d f = _mm512_roundscale_pd(_mm512_fmadd_pd(t, scale, h),
                                             _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
      return _mm512_cvttpd_epi32(_mm512_max_pd(_mm512_min_pd(f, hi), lo));
    };
    return _mm512_inserti64x4(_mm512_castsi256_si512(q(t0)), q(t1), 1);
  }
};

struct Acc8 {
  __m512i t0, t1;
  void reset(std::int64_t bias) noexcept { t0 = t1 = _mm512_set1_epi64(bias); }
  void add(__m512i a) noexcept {
    t0 = _mm512_add_epi64(t0, _mm512_cvtepi32_epi64(_mm512_castsi512_si256(a)));
    t1 = _mm512_add_epi64(t1, _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(a, 1)));
  }
  // sat16((t + 2^(s-1)) >> s) as 16 int32 lanes, s >= 1.
  __m512i requantize(__m128i count, std::int64_t half) const noexcept {
    const __m512i h = _mm512_set1_epi64(half);
    const __m512i hi = _mm512_set1_epi64(kInt16Max), lo = _mm512_set1_epi64(kInt16Min);
    auto q = [&](__m512i t) {
      const __m512i v = _mm512_sra_epi64(_mm512_add_epi64(t, h), count);
      return _mm512_cvtepi64_epi32(_mm512_max_epi64(_mm512_min_epi64(v, hi), lo));
    };
    return _mm512_inserti64x4(_mm512_castsi256_si512(q(t0)), q(t1), 1);
  }
  void store(std::int64_t* p) const noexcept {
    _mm512_storeu_si512(p, t0);
    _mm512_storeu_si512(p + 8, t1);
  }
};

// One chunk of the 8 rows of a group for the 16 samples of a block: T[r] +=
// the int32 lane sums over the chunk's pairs [xp, xe). wp: row 0's weight
// pair at the chunk's first pair (row r's at wp + 2 r, the next pair 16
// elements on). Returns with xp = xe and wp past the chunk.
//
// Inline assembly, not intrinsics: from intrinsics GCC 12 copied every
// accumulator into another register and back on every step (16 moves per 8
// multiply-adds), as it did in int16_256.inc, and did not fold the weight
// broadcast into vpdpwssd's memory operand. Here each step is one load of the
// samples' pair and 8 vpdpwssd with the weight pair broadcast from memory
// ({1to16}); without VNNI, vpbroadcastd + vpmaddwd + vpaddd (vpmaddwd has
// no broadcast form). The chunk's sums go to a0..a7.
template <class Acc>
inline void add_chunk8(const std::int16_t*& xp, const std::int16_t* xe, const std::int16_t*& wp,
                       Acc T[8]) noexcept {
  __m512i x, a0, a1, a2, a3, a4, a5, a6, a7;
#if STAR_K_DP == 2
  __asm__(
      "vpxord %[a0], %[a0], %[a0]\n\t"
      "vpxord %[a1], %[a1], %[a1]\n\t"
      "vpxord %[a2], %[a2], %[a2]\n\t"
      "vpxord %[a3], %[a3], %[a3]\n\t"
      "vpxord %[a4], %[a4], %[a4]\n\t"
      "vpxord %[a5], %[a5], %[a5]\n\t"
      "vpxord %[a6], %[a6], %[a6]\n\t"
      "vpxord %[a7], %[a7], %[a7]\n"
      "1:\n\t"
      "vmovdqu64 (%[xp]), %[x]\n\t"
      "vpdpwssd (%[wp])%{1to16%}, %[x], %[a0]\n\t"
      "vpdpwssd 4(%[wp])%{1to16%}, %[x], %[a1]\n\t"
      "vpdpwssd 8(%[wp])%{1to16%}, %[x], %[a2]\n\t"
      "vpdpwssd 12(%[wp])%{1to16%}, %[x], %[a3]\n\t"
      "vpdpwssd 16(%[wp])%{1to16%}, %[x], %[a4]\n\t"
      "vpdpwssd 20(%[wp])%{1to16%}, %[x], %[a5]\n\t"
      "vpdpwssd 24(%[wp])%{1to16%}, %[x], %[a6]\n\t"
      "vpdpwssd 28(%[wp])%{1to16%}, %[x], %[a7]\n\t"
      "add $64, %[xp]\n\t"
      "add $32, %[wp]\n\t"
      "cmp %[xe], %[xp]\n\t"
      "jne 1b"
      : [a0] "=&v"(a0), [a1] "=&v"(a1), [a2] "=&v"(a2), [a3] "=&v"(a3), [a4] "=&v"(a4),
        [a5] "=&v"(a5), [a6] "=&v"(a6), [a7] "=&v"(a7), [x] "=&v"(x), [xp] "+r"(xp), [wp] "+r"(wp)
      : [xe] "r"(xe)
      : "cc", "memory");
#else
  __m512i t;
#define STAR_MADD_ROW(r, off, op) \
  "vpbroadcastd " off             \
  "(%[wp]), %[t]\n\t"             \
  "vpmaddwd %[x], %[t], " op "\n\t"
#define STAR_MADD_ADD(r, off)     \
  "vpbroadcastd " off             \
  "(%[wp]), %[t]\n\t"             \
  "vpmaddwd %[x], %[t], %[t]\n\t" \
  "vpaddd %[t], %[a" #r "], %[a" #r "]\n\t"
  // The first pair initialises a0..a7, so nothing needs zeroing.
  __asm__(
      "vmovdqu64 (%[xp]), %[x]\n\t"
      STAR_MADD_ROW(0, "0", "%[a0]") STAR_MADD_ROW(1, "4", "%[a1]")
      STAR_MADD_ROW(2, "8", "%[a2]") STAR_MADD_ROW(3, "12", "%[a3]")
      STAR_MADD_ROW(4, "16", "%[a4]") STAR_MADD_ROW(5, "20", "%[a5]")
      STAR_MADD_ROW(6, "24", "%[a6]") STAR_MADD_ROW(7, "28", "%[a7]")
      "add $64, %[xp]\n\t"
      "add $32, %[wp]\n\t"
      "cmp %[xe], %[xp]\n\t"
      "je 2f\n"
      "1:\n\t"
      "vmovdqu64 (%[xp]), %[x]\n\t"
      STAR_MADD_ADD(0, "0") STAR_MADD_ADD(1, "4") STAR_MADD_ADD(2, "8") STAR_MADD_ADD(3, "12")
      STAR_MADD_ADD(4, "16") STAR_MADD_ADD(5, "20") STAR_MADD_ADD(6, "24") STAR_MADD_ADD(7, "28")
      "add $64, %[xp]\n\t"
      "add $32, %[wp]\n\t"
      "cmp %[xe], %[xp]\n\t"
      "jne 1b\n"
      "2:"
      : [a0] "=&v"(a0), [a1] "=&v"(a1), [a2] "=&v"(a2), [a3] "=&v"(a3), [a4] "=&v"(a4),
        [a5] "=&v"(a5), [a6] "=&v"(a6), [a7] "=&v"(a7), [x] "=&v"(x), [t] "=&v"(t),
        [xp] "+r"(xp), [wp] "+r"(wp)
      : [xe] "r"(xe)
      : "cc", "memory");
#undef STAR_MADD_ROW
#undef STAR_MADD_ADD
#endif
  T[0].add(a0);
  T[1].add(a1);
  T[2].add(a2);
  T[3].add(a3);
  T[4].add(a4);
  T[5].add(a5);
  T[6].add(a6);
  T[7].add(a7);
}

// What group_chunks_hl and group_uniform_hl read and write (offsets fixed:
// the assembly names them): c[0] the carry's constant (below), c[1] b (all
// lanes), c[2] s - b; init[r], init[8 + r] the starting lo and hi of row r;
// z[r] row r's requantised sums (AccHL::requantize), written at the end.
struct alignas(64) GroupIO {
  __m512i c[3];           // bytes 0 .. 191
  __m512i z[8];           // 192 .. 703
  std::int32_t init[16];  // 704 .. 767
};
static_assert(offsetof(GroupIO, z) == 192 && offsetof(GroupIO, init) == 704);

// All the chunks of a row group for AccHL sums, in one piece of assembly
// (S: GroupIO); ce .. cn: the group's chunk ends (PackedWeights::group_end),
// xp / wp as add_chunk8's, blk the block.
// From C++ (add_chunk8, then AccHL::add per chunk) GCC 12 moved all 16
// running sums to other registers and back after every chunk and spilled one
// of them to the stack: 16 moves, a load and a store per 8 carries. Here the
// registers are fixed: zmm0-7 the chunk sums, zmm8-15 lo, zmm16-23 hi, zmm24
// the carry's constant, zmm25 the samples' pair (named as clobbers: a
// clobbered xmm register is the whole zmm register). The sums start from
// S->init (broadcast) and leave requantised in S->z: through memory as 16
// dwords and 8 vectors, not 33 vectors (lo and hi both ways), which had cost
// the 4 KB actor (3 chunks a group) about 5%.
// The carry (AccHL::add): lo += a, hi += a >> b. With b = 16 (hi16) the
// high part is one vpdpwssd against the word pair (0, 1) in every lane:
// 0 lo16(a) + 1 hi16(a) = the signed high half of a = a >> 16 exactly, so a
// carry costs 2 operations instead of 3; otherwise c[0] holds b.
template <bool hi16>
inline void group_chunks_hl(const std::int16_t*& xp, const std::int16_t*& wp, const int* ce,
                            const int* cn, const std::int16_t* blk, GroupIO* S) noexcept {
#define STAR_R8(M) M(0, 8, 16) M(1, 9, 17) M(2, 10, 18) M(3, 11, 19) \
  M(4, 12, 20) M(5, 13, 21) M(6, 14, 22) M(7, 15, 23)
#define STAR_LOAD(a, l, h)                                    \
  "vpbroadcastd 704+" #a "*4(%[S]), %%zmm" #l "\n\t"          \
  "vpbroadcastd 736+" #a "*4(%[S]), %%zmm" #h "\n\t"
// AccHL::requantize: d = lo - (hi << b), z = (hi + (d >>> b)) >> (s - b).
#define STAR_REQUANTIZE(a, l, h)                              \
  "vpsllvd 64(%[S]), %%zmm" #h ", %%zmm" #a "\n\t"            \
  "vpsubd %%zmm" #a ", %%zmm" #l ", %%zmm" #a "\n\t"          \
  "vpsrlvd 64(%[S]), %%zmm" #a ", %%zmm" #a "\n\t"            \
  "vpaddd %%zmm" #h ", %%zmm" #a ", %%zmm" #a "\n\t"          \
  "vpsravd 128(%[S]), %%zmm" #a ", %%zmm" #a "\n\t"           \
  "vmovdqu64 %%zmm" #a ", 192+" #a "*64(%[S])\n\t"
#define STAR_ZERO(a, l, h) "vpxord %%zmm" #a ", %%zmm" #a ", %%zmm" #a "\n\t"
#define STAR_DP(a, l, h) "vpdpwssd " #a "*4(%[wp])%{1to16%}, %%zmm25, %%zmm" #a "\n\t"
#define STAR_CARRY_DP(a, l, h)                                \
  "vpaddd %%zmm" #a ", %%zmm" #l ", %%zmm" #l "\n\t"          \
  "vpdpwssd %%zmm24, %%zmm" #a ", %%zmm" #h "\n\t"
#define STAR_CARRY_SH(a, l, h)                                \
  "vpaddd %%zmm" #a ", %%zmm" #l ", %%zmm" #l "\n\t"          \
  "vpsravd %%zmm24, %%zmm" #a ", %%zmm" #a "\n\t"             \
  "vpaddd %%zmm" #a ", %%zmm" #h ", %%zmm" #h "\n\t"
#define STAR_GROUP_ASM(CARRY)                                 \
  STAR_R8(STAR_LOAD)                                          \
  "vmovdqu64 (%[S]), %%zmm24\n"                               \
  "2:\n\t"                                                    \
  "movslq (%[ce]), %[t]\n\t"                                  \
  "add $4, %[ce]\n\t"                                         \
  "shl $6, %[t]\n\t"                                          \
  "add %[blk], %[t]\n\t"                                      \
  STAR_R8(STAR_ZERO)                                          \
  "1:\n\t"                                                    \
  "vmovdqu64 (%[xp]), %%zmm25\n\t"                            \
  STAR_R8(STAR_DP)                                            \
  "add $64, %[xp]\n\t"                                        \
  "add $32, %[wp]\n\t"                                        \
  "cmp %[t], %[xp]\n\t"                                       \
  "jne 1b\n\t"                                                \
  STAR_R8(CARRY)                                              \
  "cmp %[cn], %[ce]\n\t"                                      \
  "jne 2b\n\t"                                                \
  STAR_R8(STAR_REQUANTIZE)
  long t;
#define STAR_GROUP_OPERANDS                                                            \
  : [xp] "+&r"(xp), [wp] "+&r"(wp), [ce] "+&r"(ce), [t] "=&r"(t)                        \
  : [cn] "r"(cn), [blk] "r"(blk), [S] "r"(S)                                           \
  : "cc", "memory", "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7",     \
    "xmm8", "xmm9", "xmm10", "xmm11", "xmm12", "xmm13", "xmm14", "xmm15", "xmm16",     \
    "xmm17", "xmm18", "xmm19", "xmm20", "xmm21", "xmm22", "xmm23", "xmm24", "xmm25"
  if constexpr (hi16) {
    __asm__ volatile(STAR_GROUP_ASM(STAR_CARRY_DP) STAR_GROUP_OPERANDS);
  } else {
    __asm__ volatile(STAR_GROUP_ASM(STAR_CARRY_SH) STAR_GROUP_OPERANDS);
  }
#undef STAR_GROUP_OPERANDS
#undef STAR_GROUP_ASM
}

// The same for a group with uniform chunks (PackedWeights::uni_len = L > 0):
// its pairs in the order of uni_off (p .. pe, whole chunks of L entries, 64 j
// for pair j: the samples' pair at blk + p[i] bytes) against the weights
// copied in that order (wp: 16 a pair). Every chunk has L pairs, so its loop
// is written out L times (.rept) and has no exit of its own: the greedy
// chunks' inner loop ran 3 to 6 times, varying from chunk to chunk, and its
// exits cost about 9% (measured against chunks of a fixed length). The
// pairs' offsets are immediates (.set / .rept, symbol .Lstar_k).
template <bool hi16, int L>
inline void group_uniform_hl(const int* p, const int* pe, const std::int16_t* wp,
                             const std::int16_t* blk, GroupIO* S) noexcept {
#define STAR_DPU(a, l, h) \
  "vpdpwssd .Lstar_k*32+" #a "*4(%[wp])%{1to16%}, %%zmm25, %%zmm" #a "\n\t"
#define STAR_UNIFORM_ASM(CARRY)                               \
  STAR_R8(STAR_LOAD)                                          \
  "vmovdqu64 (%[S]), %%zmm24\n"                               \
  "2:\n\t"                                                    \
  STAR_R8(STAR_ZERO)                                          \
  ".set .Lstar_k, 0\n\t"                                      \
  ".rept %c[L]\n\t"                                           \
  "movslq .Lstar_k*4(%[p]), %[u]\n\t"                         \
  "vmovdqu64 (%[blk],%[u]), %%zmm25\n\t"                      \
  STAR_R8(STAR_DPU)                                           \
  ".set .Lstar_k, .Lstar_k+1\n\t"                             \
  ".endr\n\t"                                                 \
  "add %[L4], %[p]\n\t"                                       \
  "add %[L32], %[wp]\n\t"                                     \
  STAR_R8(CARRY)                                              \
  "cmp %[pe], %[p]\n\t"                                       \
  "jne 2b\n\t"                                                \
  STAR_R8(STAR_REQUANTIZE)
  long u;
#define STAR_UNIFORM_OPERANDS                                                          \
  : [p] "+&r"(p), [wp] "+&r"(wp), [u] "=&r"(u)                                         \
  : [pe] "r"(pe), [blk] "r"(blk), [S] "r"(S), [L] "i"(L), [L4] "i"(4 * L),             \
    [L32] "i"(32 * L)                                                                  \
  : "cc", "memory", "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7",     \
    "xmm8", "xmm9", "xmm10", "xmm11", "xmm12", "xmm13", "xmm14", "xmm15", "xmm16",     \
    "xmm17", "xmm18", "xmm19", "xmm20", "xmm21", "xmm22", "xmm23", "xmm24", "xmm25"
  if constexpr (hi16) {
    __asm__ volatile(STAR_UNIFORM_ASM(STAR_CARRY_DP) STAR_UNIFORM_OPERANDS);
  } else {
    __asm__ volatile(STAR_UNIFORM_ASM(STAR_CARRY_SH) STAR_UNIFORM_OPERANDS);
  }
#undef STAR_UNIFORM_OPERANDS
#undef STAR_UNIFORM_ASM
#undef STAR_DPU
}
#undef STAR_CARRY_SH
#undef STAR_CARRY_DP
#undef STAR_DP
#undef STAR_ZERO
#undef STAR_REQUANTIZE
#undef STAR_LOAD
#undef STAR_R8

// group_uniform_hl<hi16, L> for the group's L (1 .. kMaxUniform).
template <bool hi16, int L = 1>
inline void group_uniform_at(int len, const int* p, const int* pe, const std::int16_t* wp,
                             const std::int16_t* blk, GroupIO* S) noexcept {
  if constexpr (L <= PackedWeights::kMaxUniform) {
    if (len == L) {
      group_uniform_hl<hi16, L>(p, pe, wp, blk, S);
    } else {
      group_uniform_at<hi16, L + 1>(len, p, pe, wp, blk, S);
    }
  }
}

// Z[r] = row r's requantised sums from T (not yet saturated to int16).
template <class Acc>
[[gnu::always_inline]] inline void block_requantize(const BlockLayer& L, const Acc T[8],
                                                    __m512i Z[8]) noexcept {
  if constexpr (std::is_same_v<Acc, AccHL>) {
    const __m128i rest = _mm_cvtsi32_si128(L.shift - L.hi_lo);
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) Z[r] = T[r].requantize(rest);
  } else if constexpr (std::is_same_v<Acc, AccF64>) {
    const __m512d scale = _mm512_set1_pd(std::ldexp(1.0, -L.shift));
    const __m512d h = _mm512_set1_pd(L.shift > 0 ? 0.5 : 0.0);
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) Z[r] = T[r].requantize(scale, h);
  } else if (L.shift > 0) {
    const __m128i cnt = _mm_cvtsi32_si128(L.shift);
    const std::int64_t half = std::int64_t(1) << (L.shift - 1);
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) Z[r] = T[r].requantize(cnt, half);
  } else {
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) {
      std::int64_t t[16];
      alignas(64) std::int32_t z[16];
      T[r].store(t);
      for (int l = 0; l < 16; ++l) z[l] = requantize(t[l], L.shift);
      Z[r] = _mm512_load_si512(z);
    }
  }
}

// Rows o..o+7 (o % 8 == 0: row group o / 8) of a layer for the 16 samples of
// a block, of which the first `rows` count: to the next layer's block (nblk)
// or, for the last layer, to y[s * ystride + o + r] (ystride >= o + 8).
template <class Acc, bool hi16 = false>
[[gnu::always_inline]] inline void block_rows(const BlockLayer& L, int o, int rows,
                                              const std::int16_t* blk, std::int16_t* nblk,
                                              std::int16_t* y, int ystride) noexcept {
  const PackedWeights& P = *L.w;
  const int g = o / 8;
  const std::int16_t* xp = blk;
  const std::int16_t* wp = P.data() + std::size_t(g) * std::size_t(P.np) * 16;
  const int c0 = P.group_begin[std::size_t(g)], c1 = P.group_begin[std::size_t(g) + 1];
  __m512i Z[8];
  if constexpr (std::is_same_v<Acc, AccHL> && STAR_K_DP == 2) {
    GroupIO io;
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) {  // AccHL::reset's values, as scalars
      const std::int64_t S0 =
          (r < rows ? L.bias_acc[o + r] : 0) + (std::int64_t(1) << (L.shift - 1));
      io.init[r] = static_cast<std::int32_t>(static_cast<std::uint32_t>(S0));
      io.init[8 + r] = static_cast<std::int32_t>(S0 >> L.hi_lo);
    }
    io.c[0] = _mm512_set1_epi32(hi16 ? 0x10000 : L.hi_lo);
    io.c[1] = _mm512_set1_epi32(L.hi_lo);
    io.c[2] = _mm512_set1_epi32(L.shift - L.hi_lo);
    GroupIO* S = &io;
    if (const int len = P.uni_len[std::size_t(g)]; len > 0) {
      const int* p = P.uni_off.data() + P.uni_begin[std::size_t(g)];
      const int* pe = P.uni_off.data() + P.uni_begin[std::size_t(g) + 1];
      group_uniform_at<hi16>(len, p, pe, P.uni_w.data() + 16 * P.uni_begin[std::size_t(g)], blk,
                             S);
    } else {
      group_chunks_hl<hi16>(xp, wp, P.group_end.data() + c0, P.group_end.data() + c1, blk, S);
    }
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) Z[r] = io.z[r];
  } else {
    Acc T[8];
    STAR_UNROLL
    for (int r = 0; r < 8; ++r) {
      const std::int64_t bias = r < rows ? L.bias_acc[o + r] : 0;
      if constexpr (std::is_same_v<Acc, AccHL>) {
        T[r].reset(bias + (std::int64_t(1) << (L.shift - 1)), L.hi_lo);
      } else {
        T[r].reset(bias);
      }
    }
    for (int c = c0; c < c1; ++c)
      add_chunk8(xp, blk + 32 * std::size_t(P.group_end[std::size_t(c)]), wp, T);
    block_requantize(L, T, Z);
  }

  // Rows (o + 2p, o + 2p + 1) as int16 lanes [z(s0), z'(s0), z(s1), ...]:
  // packs saturates and gives, per 128-bit lane, 4 samples of one row then of
  // the other; the byte shuffle interleaves them.
  const __m512i inter =
      _mm512_broadcast_i32x4(_mm_setr_epi8(0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15));
  __m512i v[4];
  STAR_UNROLL
  for (int p = 0; p < 4; ++p) {
    v[p] = _mm512_setzero_si512();
    if (2 * p >= rows) continue;
    v[p] = _mm512_shuffle_epi8(_mm512_packs_epi32(Z[2 * p], Z[2 * p + 1]), inter);
    if (L.tanh && nblk == nullptr) v[p] = tanh_q15_epi16(v[p]);
  }
  if (nblk != nullptr) {
    STAR_UNROLL
    for (int p = 0; p < 4; ++p) {
      if (2 * p < rows) _mm512_storeu_si512(nblk + 16 * o + 32 * p, v[p]);
    }
    return;
  }
  // Rows o..o+7 of each sample (16 bytes): a 4 x 4 transpose of dwords per
  // 128-bit lane; lane q of s[k] holds sample 4 q + k.
  const __m512i a = _mm512_unpacklo_epi32(v[0], v[1]), b = _mm512_unpackhi_epi32(v[0], v[1]);
  const __m512i c = _mm512_unpacklo_epi32(v[2], v[3]), d = _mm512_unpackhi_epi32(v[2], v[3]);
  const __m512i s[4] = {_mm512_unpacklo_epi64(a, c), _mm512_unpackhi_epi64(a, c),
                        _mm512_unpacklo_epi64(b, d), _mm512_unpackhi_epi64(b, d)};
  alignas(64) std::int16_t t[4][32];
  STAR_UNROLL
  for (int k = 0; k < 4; ++k) _mm512_store_si512(t[k], s[k]);
  for (int q = 0; q < 4; ++q) {
    for (int k = 0; k < 4; ++k) {
      std::memcpy(y + std::size_t(4 * q + k) * std::size_t(ystride) + std::size_t(o), t[k] + 8 * q,
                  16);
    }
  }
}

// One layer for the 16 samples of a block, a row group at a time. The last
// layer (nblk null) writes y with a row stride of at least out rounded up to 8.
inline void layer_block(const BlockLayer& L, const std::int16_t* blk, std::int16_t* nblk,
                        std::int16_t* y, int ystride) noexcept {
  const int out = L.w->out;
  for (int o = 0; o < out; o += 8) {
    const int rows = std::min(8, out - o);
    switch (L.sums) {
      case BlockSums::int32_parts:
        if constexpr (STAR_K_DP == 2) {
          if (L.hi_lo == 16) {
            block_rows<AccHL, true>(L, o, rows, blk, nblk, y, ystride);
            break;
          }
        }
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
  if (L.tanh && nblk != nullptr) {
    for (int k = 0; k < num_pairs(out); ++k) {
      std::int16_t* q = nblk + 32 * k;
      _mm512_storeu_si512(q, tanh_q15_epi16(load512(q)));
    }
  }
}

// The peak-rate probe's work on zmm (int16_256.inc's madd_burst, 32 MACs an
// instruction).
inline constexpr int kBurstChains = 10;
inline std::int32_t madd_burst(long steps) noexcept {
  __m512i a0 = _mm512_set1_epi16(1), a1 = _mm512_set1_epi16(2), a2 = _mm512_set1_epi16(3),
          a3 = _mm512_set1_epi16(4), a4 = _mm512_set1_epi16(5), a5 = _mm512_set1_epi16(6),
          a6 = _mm512_set1_epi16(7), a7 = _mm512_set1_epi16(8), a8 = _mm512_set1_epi16(9),
          a9 = _mm512_set1_epi16(10);
  __m512i w = _mm512_set1_epi16(3);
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
    __asm__ volatile("" : "+v"(w));
  }
  const __m512i s =
      _mm512_add_epi32(_mm512_add_epi32(_mm512_add_epi32(a0, a1), _mm512_add_epi32(a2, a3)),
                       _mm512_add_epi32(_mm512_add_epi32(a4, a5), _mm512_add_epi32(a6, a7)));
  // lane 0 (GCC's _mm512_reduce_add_epi32 adds in int, which UBSan reports as
  // overflow for these wrapping sums)
  return _mm_cvtsi128_si32(_mm512_castsi512_si128(_mm512_add_epi32(s, _mm512_add_epi32(a8, a9))));
}

}  // namespace star::detail::STAR_K_NS
