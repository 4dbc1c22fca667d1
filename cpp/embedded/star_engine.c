/* The embedded inference engine of `star export` (python/star/hardware/export.py).
 *
 * This is the C99 code of every exported header: the fixed-point helpers, the tanh
 * unit, the inference functions, the blob loader of streamed weights, the weight
 * selectors, the joint clipping and the robot's forward kinematics. The exporter writes
 * one self-contained header from it: the network's data (formats as macros, weight
 * arrays, layer and network tables, the tanh coefficients, joint limits, the robot's
 * kinematic chain, the inner actors' table, the sector boundaries), generated, with the
 * sections of this file between them. docs/embedded.md is the user's guide.
 *
 *   - A section runs from a line "// export: NAME" to the next "// export: end"; the
 *     exporter copies its lines verbatim (not the two marker lines). Everything outside
 *     the sections, like this comment and the stand-in data below, stays here.
 *   - Symbols are written with the prefix star_ / STAR_; the exporter replaces those
 *     (at the start of an identifier) by the header's prefix (--prefix), lower and
 *     upper case.
 *   - The arithmetic is docs/fixed_point.md's, the same as cpp/include/star/ and the
 *     NumPy reference (python/star/hardware/quantize.py); tests/test_export.py checks
 *     that exported headers compute what star._core computes, bit for bit, and that
 *     this file compiles on its own as strict C99 (with the stand-in data below).
 *   - The selector is the integer arithmetic of cpp/include/star/selector.hpp and
 *     star.kinematics.task_space (no libm, no floating-point rounding: exact on every
 *     target and under any floating-point flags; tests/test_selector.py).
 *   - The tanh coefficients are not written here: the exporter emits star_tanh_coef
 *     from star._core.tanh_coefficients(), the table of cpp/include/star/tanh_unit.hpp.
 *     The segment shift (11) and the coefficients' extra bits (2) of the tanh unit are
 *     the literals of star_tanh_q15 (tests/test_export.py pins the unit to the core's
 *     on all 65536 inputs).
 *   - No floating-point equality, no libm but in star_fk, non-finite inputs found from
 *     the bit pattern (so -ffast-math cannot remove the checks); clean under -Wall
 *     -Wextra -Wpedantic -Wfloat-equal -Wconversion -Wstack-usage -Werror, C99 and C++.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

// export: config
/* Where the weights go, and how many copies (define these before including the header):
 *   STAR_WEIGHTS_ATTR  an attribute written after every weight, bias and tanh array, e.g.
 *                      __attribute__((section(".star_weights"))) for a linker section
 *                      (external flash, a memory-mapped QSPI region);
 *   STAR_AVR_PROGMEM   on AVR: those arrays in program memory (PROGMEM, the same bytes
 *                      as avr-gcc's __flash), read with pgm_read_word;
 *   STAR_SHARED_DATA   (in every file that includes the header): the data have external
 *                      linkage, defined in the one file that also defines
 *                      STAR_IMPLEMENTATION and declared in the others, so several C files
 *                      share one copy. Without it the data are static: one copy per file. */
#if defined(STAR_AVR_PROGMEM)
#include <avr/pgmspace.h>
#ifndef STAR_WEIGHTS_ATTR
#define STAR_WEIGHTS_ATTR PROGMEM
#endif
#define STAR_RD16(p) ((int16_t)pgm_read_word(p))
#else
#define STAR_RD16(p) (*(p))
#endif
#ifndef STAR_WEIGHTS_ATTR
#define STAR_WEIGHTS_ATTR
#endif
/* The dual-MAC inner loop (SMLALD: two 16 x 16 products added to a 64-bit accumulator in
 * one instruction) where the target has the DSP extension (Cortex-M4, M7, M33 with DSP,
 * ARMv6 and ARMv7-A / R in A32 or T32); the plain C loop elsewhere, or where the user
 * defines STAR_NO_DSP. Both give the same bits (star_dot2). arm_acle.h is the compiler's
 * own header (GCC, Clang, armclang: ACLE's __smlald), not CMSIS. */
#if defined(__ARM_FEATURE_DSP) && defined(__ARM_FEATURE_SIMD32) && !defined(STAR_NO_DSP) && \
    !defined(STAR_AVR_PROGMEM)
#define STAR_DUAL_MAC 1
#include <arm_acle.h>
#else
#define STAR_DUAL_MAC 0
#endif
#if defined(STAR_SHARED_DATA) && !defined(STAR_IMPLEMENTATION)
#define STAR_DECLARE_ONLY
#endif
#if !defined(STAR_SHARED_DATA)
#define STAR_DATA static
#elif defined(__cplusplus)
#define STAR_DATA extern /* a const definition has internal linkage in C++ without it */
#else
#define STAR_DATA
#endif
// export: end

// export: types
/* Arithmetic right shift of negative values is implementation-defined in C99;
 * this header needs the usual arithmetic one (else a negative array size
 * stops the build). */
typedef char star_requires_arithmetic_shift[((-1) >> 1) == -1 ? 1 : -1];

typedef struct {
    const int16_t *w;  /* out x in, row-major */
    const int16_t *b;  /* out */
    int32_t in, out;
    int32_t shift;      /* accumulator -> output format (right shift; < 0: left) */
    int32_t bias_shift; /* bias -> accumulator format (left shift) */
    int32_t tanh;       /* 1: tanh after this layer */
} star_layer_t;

typedef struct {
    const star_layer_t *layers;
    int32_t num_layers;
    int32_t input_frac, output_frac;
} star_network_t;
// export: end

/* Stand-in data, so that this file compiles on its own: one 1 -> 1 network without
 * tanh, zero tanh coefficients, one partition with one inner actor, a one-joint arm. An
 * exported header has the real data instead. */
#define STAR_NUM_NETWORKS 2
#define STAR_INPUT_DIM 1
#define STAR_OUTPUT_DIM 1
#define STAR_MAX_WIDTH 1
#define STAR_MAX_LAYERS 1
#define STAR_NUM_PARTITIONS 1
#define STAR_NUM_DIRECT 1
#define STAR_NUM_INNER 1
#define STAR_BLOB_ID 0u
static const int16_t star_stub_w[1] = {16384};
static const int16_t star_stub_b[1] = {0};
static const star_layer_t star_stub_layers[1] = {{star_stub_w, star_stub_b, 1, 1, 14, 0, 0}};
static const star_network_t star_networks[STAR_NUM_NETWORKS] = {{star_stub_layers, 1, 12, 12},
                                                                {star_stub_layers, 1, 12, 12}};
static const int16_t star_tanh_coef[5][16] = {{0}};
static const int32_t star_inner_partition[1] = {0};
static const double star_inner_r_xy[1] = {0.1};
static const int64_t star_sector_dir[STAR_NUM_PARTITIONS][2] = {{0, 4503599627370496}};
static const float star_joint_lo[STAR_OUTPUT_DIM] = {-1.0f};
static const float star_joint_hi[STAR_OUTPUT_DIM] = {1.0f};
static const double star_fk_rot[STAR_OUTPUT_DIM][3][3] = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
static const double star_fk_trans[STAR_OUTPUT_DIM][3] = {{0, 0, 0.1}};
static const double star_fk_tip[3] = {0.2, 0, 0};

// export: engine
static inline int16_t star_sat16(int64_t v) {
    return (int16_t)(v > 32767 ? 32767 : (v < -32768 ? -32768 : v));
}

static inline int16_t star_sat16_32(int32_t v) {
    return (int16_t)(v > 32767 ? 32767 : (v < -32768 ? -32768 : v));
}

/* The s > 0 case for s < 32 (every shipped layer) with 32-bit shifts: t = acc + 2^(s-1)
 * in int64 as before; its floor(t / 2^s) has the high word h >> s and the low word
 * (l >> s) | (h << (32 - s)) (h, l: t's words); when the high word is not the low word's
 * sign, the quotient is outside int32 and saturates to t's sign. The same value as the
 * 64-bit shift, in fewer instructions on 32-bit cores (the uint32 -> int32 conversion is
 * the two's-complement one every compiler this header targets makes). */
static inline int16_t star_round_shift(int64_t acc, int32_t s) {
    const int64_t t = acc + (int64_t)((uint32_t)1 << (s - 1));
    const int32_t h = (int32_t)(t >> 32);
    const uint32_t l = (uint32_t)((uint64_t)t & 0xffffffffu);
    const int32_t lo = (int32_t)((l >> s) | ((uint32_t)h << (32 - s)));
    if ((h >> s) != (lo < 0 ? -1 : 0)) return (int16_t)(h < 0 ? -32768 : 32767);
    return star_sat16_32(lo);
}

/* sat16(floor((acc + 2^(s-1)) / 2^s)) for s > 0 (round half up), acc for s = 0,
 * acc * 2^-s for s < 0 (clamped first: it saturates anyway). */
static inline int16_t star_requantize(int64_t acc, int32_t s) {
    if (s > 0 && s < 32) return star_round_shift(acc, s);
    if (s > 0) return star_sat16((acc + ((int64_t)1 << (s - 1))) >> s);
    if (s == 0) return star_sat16(acc);
    {
        const int64_t lim = (int64_t)1 << 31;
        const int64_t c = acc > lim ? lim : (acc < -lim ? -lim : acc);
        return star_sat16(c * ((int64_t)1 << (-s)));
    }
}

/* (x y + 2^14) >> 15: the tanh unit's rounding multiply. */
static inline int32_t star_mulhrs(int32_t x, int32_t y) {
    return (x * y + (1 << 14)) >> 15;
}

/* tanh of a Q3.12 value as Q0.15: a = min(|z|, 32767), segment a >> 11, place t in
 * it as Q0.15 in [-1, 1), Horner with sums in int16 range; exactly odd, monotone. */
static inline int16_t star_tanh_q15(int16_t z) {
    int32_t a = z < 0 ? -(int32_t)z : (int32_t)z;
    int32_t s, t, p, y, k;
    if (a > 32767) a = 32767;
    s = a >> 11;
    t = ((a & ((1 << 11) - 1)) << (16 - 11)) - 32768;
    p = STAR_RD16(&star_tanh_coef[4][s]);
    for (k = 3; k >= 1; --k) p = STAR_RD16(&star_tanh_coef[k][s]) + star_mulhrs(t, p);
    y = STAR_RD16(&star_tanh_coef[0][s]) + (star_mulhrs(t, p) >> 2);
    return (int16_t)(z < 0 ? -y : y);
}

/* sum_i w[i] x[i] + acc over n terms; ram: w in data memory (a loaded network), else
 * where STAR_WEIGHTS_ATTR put it (read with STAR_RD16). */
static inline int64_t star_dot(const int16_t *w, const int16_t *x, int32_t n, int64_t acc,
                               int ram) {
    int32_t i;
    if (ram) {
        for (i = 0; i < n; ++i) acc += (int32_t)w[i] * (int32_t)x[i];
    } else {
        for (i = 0; i < n; ++i) acc += (int32_t)STAR_RD16(&w[i]) * (int32_t)x[i];
    }
    return acc;
}

#if STAR_DUAL_MAC
/* Rows w0 and w1 (n terms each) times x, added to *a0 and *a1: the products of star_dot,
 * two at a time. SMLALD adds w[i] x[i] + w[i+1] x[i+1] to a 64-bit accumulator exactly
 * (each product is at most 2^30 in magnitude; no saturation, no rounding, 64-bit wrap
 * only), so each sum is the plain loop's sum of the same products: the same int64 for
 * every input. On a big-endian target both words have their halves swapped alike, which
 * pairs the same products. A word load of two int16 may be unaligned (odd widths), which
 * ARMv7-M / ARMv7E-M and ARMv6 and later allow for LDR. The two rows share each load of x.
 * The main loop (four columns of both rows a turn, 12 instructions per 8 MACs) is inline
 * assembly because GCC 12, with the whole network inlined around it, spills the
 * accumulators or the loop's end of the same loop written in C (per DRV90L inference on
 * the M4 at -O2: 13,214 instructions with two columns a turn in C, 14,158 with four,
 * 11,742 with this; docs/embedded.md). The tail is C (memcpy: one LDR, no strict-aliasing
 * breach). */
static inline void star_dot2(const int16_t *w0, const int16_t *w1, const int16_t *x, int32_t n,
                             int64_t *a0, int64_t *a1) {
    int64_t s0 = *a0, s1 = *a1;
    int32_t i, k = n >> 2;
    if (k > 0) { /* four columns a turn; x, w0, w1 move past them */
        int32_t t0, t1, t2;
        __asm__ volatile(
            "1:\n\t"
            "ldr %[t0], [%[x]], #4\n\t"
            "ldr %[t1], [%[w0]], #4\n\t"
            "ldr %[t2], [%[w1]], #4\n\t"
            "smlald %Q[s0], %R[s0], %[t1], %[t0]\n\t"
            "smlald %Q[s1], %R[s1], %[t2], %[t0]\n\t"
            "ldr %[t0], [%[x]], #4\n\t"
            "ldr %[t1], [%[w0]], #4\n\t"
            "ldr %[t2], [%[w1]], #4\n\t"
            "smlald %Q[s0], %R[s0], %[t1], %[t0]\n\t"
            "smlald %Q[s1], %R[s1], %[t2], %[t0]\n\t"
            "subs %[k], %[k], #1\n\t"
            "bne 1b"
            : [s0] "+r"(s0), [s1] "+r"(s1), [x] "+r"(x), [w0] "+r"(w0), [w1] "+r"(w1), [k] "+r"(k),
              [t0] "=&r"(t0), [t1] "=&r"(t1), [t2] "=&r"(t2)
            :
            : "cc", "memory");
        n &= 3;
    }
    for (i = 0; i + 1 < n; i += 2) {
        int32_t xv, v0, v1;
        memcpy(&xv, x + i, sizeof xv);
        memcpy(&v0, w0 + i, sizeof v0);
        memcpy(&v1, w1 + i, sizeof v1);
        s0 = __smlald(v0, xv, s0);
        s1 = __smlald(v1, xv, s1);
    }
    if (i < n) { /* odd n: the last term */
        s0 += (int32_t)w0[i] * (int32_t)x[i];
        s1 += (int32_t)w1[i] * (int32_t)x[i];
    }
    *a0 = s0;
    *a1 = s1;
}
#endif

/* Output o of layer L from its accumulator: requantize, then tanh if the layer has it. */
static inline int16_t star_neuron(const star_layer_t *L, int64_t acc) {
    const int16_t z = star_requantize(acc, L->shift);
    return L->tanh ? star_tanh_q15(z) : z;
}

/* The bias of output o in the accumulator's format. */
static inline int64_t star_bias_acc(const star_layer_t *L, int32_t o, int ram) {
    const int16_t b = ram ? L->b[o] : STAR_RD16(&L->b[o]);
    if (L->bias_shift < 31) /* one 32 x 32 -> 64 multiply (SMULL) instead of a 64-bit shift */
        return (int64_t)b * (int64_t)((int32_t)1 << L->bias_shift);
    return (int64_t)b * ((int64_t)1 << L->bias_shift);
}

static inline void star_layer(const star_layer_t *L, const int16_t *x, int16_t *y, int ram) {
    int32_t o = 0;
#if STAR_DUAL_MAC
    for (; o + 1 < L->out; o += 2) { /* two rows at a time: one load of x for both */
        const int16_t *w0 = L->w + (size_t)o * (size_t)L->in;
        int64_t a0 = star_bias_acc(L, o, ram), a1 = star_bias_acc(L, o + 1, ram);
        star_dot2(w0, w0 + L->in, x, L->in, &a0, &a1);
        y[o] = star_neuron(L, a0);
        y[o + 1] = star_neuron(L, a1);
    }
#endif
    for (; o < L->out; ++o) {
        const int64_t acc =
            star_dot(L->w + (size_t)o * (size_t)L->in, x, L->in, star_bias_acc(L, o, ram), ram);
        y[o] = star_neuron(L, acc);
    }
}

/* The layers of net: int16 input (Q.input_frac) -> int16 output (Q.output_frac).
 * Stack: 2 x STAR_MAX_WIDTH int16 and a few words. */
static inline void star_run_q(const star_network_t *net, int ram, const int16_t *x, int16_t *y) {
    int16_t buf[2][STAR_MAX_WIDTH];
    const int16_t *cur = x;
    int32_t l;
    for (l = 0; l < net->num_layers; ++l) {
        int16_t *dst = (l + 1 == net->num_layers) ? y : buf[l % 2];
        star_layer(&net->layers[l], cur, dst, ram);
        cur = dst;
    }
}

/* 1 if x is a finite float, from its bits (so -ffast-math cannot drop the test). */
static inline int star_finite_f(float x) {
    uint32_t u;
    memcpy(&u, &x, sizeof u);
    return (u & 0x7f800000u) != 0x7f800000u;
}

/* sat16(floor(x * 2^frac + 0.5)) in double, without libm; -1 for NaN / inf. */
static inline int star_quantize_input(float x, int32_t frac, int16_t *q) {
    const double v = (double)x * (double)((int64_t)1 << frac);
    if (!star_finite_f(x)) return -1;
    if (v >= 32767.0) {
        *q = 32767;
    } else if (v <= -32768.0) {
        *q = -32767 - 1;
    } else {
        const double t = v + 0.5;
        int32_t i = (int32_t)t;
        if ((double)i > t) --i;
        *q = (int16_t)i;
    }
    return 0;
}

/* net on float input and output (exact conversions). 0, or -1 (non-finite input).
 * Stack: (STAR_INPUT_DIM + STAR_OUTPUT_DIM) int16 more than star_run_q. */
static inline int star_run_f(const star_network_t *net, int ram, const float *x, float *y) {
    int16_t xq[STAR_INPUT_DIM], yq[STAR_OUTPUT_DIM];
    int32_t i;
    float scale;
    for (i = 0; i < STAR_INPUT_DIM; ++i) {
        if (star_quantize_input(x[i], net->input_frac, &xq[i]) != 0) return -1;
    }
    star_run_q(net, ram, xq, yq);
    scale = 1.0f / (float)((int64_t)1 << net->output_frac);
    for (i = 0; i < STAR_OUTPUT_DIM; ++i) y[i] = (float)yq[i] * scale;
    return 0;
}

/* The place of network `key` among this header's networks (and the blob's): a pool's
 * partition i is key i, the inner actor of partition i key STAR_NUM_PARTITIONS + i (the
 * keys of star.pool.WeightPool), at place STAR_NUM_PARTITIONS + j, j its rank among the
 * inner actors; in a header without a pool network k is key k. -1: no such network. */
static inline int32_t star_network_slot(int key) {
    int32_t j;
    if (key >= 0 && key < STAR_NUM_DIRECT) return (int32_t)key;
    for (j = 0; j < STAR_NUM_INNER; ++j) {
        if ((int32_t)key - STAR_NUM_DIRECT == star_inner_partition[j]) return STAR_NUM_DIRECT + j;
    }
    return -1;
}
// export: end

// export: tables
/* Network `key` (star_network_slot): int16 input (Q.input_frac) -> int16 output
 * (Q.output_frac). Returns 0, or -1 if there is no such network. Stack: STAR_STACK_Q. */
static inline int star_infer_q_net(int key, const int16_t *x, int16_t *y) {
    const int32_t s = star_network_slot(key);
    if (s < 0) return -1;
    star_run_q(&star_networks[s], 0, x, y);
    return 0;
}

/* Network `key`, float in and out (exact conversions). 0, or -1 (no such network, or a
 * non-finite input). Stack: STAR_STACK_F. */
static inline int star_infer_net(int key, const float *x, float *y) {
    const int32_t s = star_network_slot(key);
    if (s < 0) return -1;
    return star_run_f(&star_networks[s], 0, x, y);
}
// export: end

// Two one-line functions: AllowShortFunctionsOnASingleLine is None in this folder
// (cpp/embedded/.clang-format), which would break them over three lines each.
// clang-format off
// export: single
/* The network of this header. */
static inline void star_infer_q(const int16_t *x, int16_t *y) { (void)star_infer_q_net(0, x, y); }
static inline int star_infer(const float *x, float *y) { return star_infer_net(0, x, y); }
// export: end
// clang-format on

// export: stream
/* Streamed weights (paper Fig. 6: the weights in external memory, one network brought
 * into SRAM per task). The networks are in a blob (star export --blob FILE), laid out as
 * docs/embedded.md says, little-endian:
 *   header, 32 bytes: "STARBLOB", u32 version (1), u32 count (STAR_NUM_NETWORKS),
 *     u32 blob id (CRC-32 of the table; STAR_BLOB_ID), u32 table offset (32),
 *     u32 largest record (bytes), u32 CRC-32 of the 28 bytes before it;
 *   table, count x 16 bytes, in slot order (star_network_slot): u32 key, u32 offset,
 *     u32 size, u32 CRC-32 of the record;
 *   records, each at a multiple of 4: u32 key, u16 layers, u8 input frac, u8 output frac,
 *     per layer {u16 in, u16 out, i8 shift, i8 bias shift, u8 tanh, u8 0}, then per layer
 *     its weights (out x in int16, row-major) and biases (out int16).
 * CRC-32 is zlib's (IEEE 802.3, reflected, polynomial 0xEDB88320).
 * The caller reads the blob (external flash, an SD card, a file) with a callback
 * read(ctx, offset, dst, size) that returns 0 when it read all size bytes. */
typedef int (*star_read_fn)(void *ctx, uint32_t offset, void *dst, uint32_t size);

/* A network loaded into the caller's buffer: its layer table points into it. */
typedef struct {
    star_layer_t layers[STAR_MAX_LAYERS];
    star_network_t net;
    int32_t key;
} star_loaded_t;

/* What star_load_net returns: 0, or one of these. */
#define STAR_E_KEY (-1)    /* no network of that key */
#define STAR_E_READ (-2)   /* the read callback failed */
#define STAR_E_BLOB (-3)   /* not this header's blob (magic, version, count, blob id) */
#define STAR_E_SIZE (-4)   /* the record does not fit the buffer, or its size is wrong */
#define STAR_E_CRC (-5)    /* the record's checksum does not match: corrupted */
#define STAR_E_FORMAT (-6) /* the record's layers do not fit this header's formats */

static inline uint32_t star_le16(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8);
}

static inline uint32_t star_le32(const uint8_t *p) {
    return star_le16(p) | (star_le16(p + 2) << 16);
}

/* zlib's CRC-32 of n bytes, continuing from crc (0 to start), 4 bits at a time. */
static inline uint32_t star_crc32(uint32_t crc, const uint8_t *p, uint32_t n) {
    static const uint32_t t[16] = {0x00000000u, 0x1db71064u, 0x3b6e20c8u, 0x26d930acu,
                                   0x76dc4190u, 0x6b6b51f4u, 0x4db26158u, 0x5005713cu,
                                   0xedb88320u, 0xf00f9344u, 0xd6d6a3e8u, 0xcb61b38cu,
                                   0x9b64c2b0u, 0x86d3d2d4u, 0xa00ae278u, 0xbdbdf21cu};
    uint32_t i;
    crc = ~crc;
    for (i = 0; i < n; ++i) {
        crc ^= p[i];
        crc = (crc >> 4) ^ t[crc & 15u];
        crc = (crc >> 4) ^ t[crc & 15u];
    }
    return ~crc;
}

/* Load network `key` (star_network_slot) from the blob into buf (buf_size bytes, at least
 * the record's size; STAR_NET_BUF_SIZE fits every network), check it (blob header,
 * table entry, size, CRC-32, every layer's shape and formats against this header's) and
 * point out's layer table into buf. 0, or a STAR_E_* code (out unusable then). Stack: 48
 * bytes of buffers and a few words. */
static inline int star_load_net(int key, star_read_fn read, void *ctx, int16_t *buf,
                                uint32_t buf_size, star_loaded_t *out) {
    uint8_t h[32];
    const uint8_t *r = (const uint8_t *)buf;
    const int32_t slot = star_network_slot(key);
    uint32_t size, nl, l, at, prev;
    if (slot < 0) return STAR_E_KEY;
    if (read(ctx, 0, h, 32) != 0) return STAR_E_READ;
    if (memcmp(h, "STARBLOB", 8) != 0 || star_le32(h + 8) != 1u ||
        star_le32(h + 12) != (uint32_t)STAR_NUM_NETWORKS || star_le32(h + 16) != STAR_BLOB_ID ||
        star_le32(h + 28) != star_crc32(0, h, 28))
        return STAR_E_BLOB;
    if (read(ctx, star_le32(h + 20) + 16u * (uint32_t)slot, h, 16) != 0) return STAR_E_READ;
    if (star_le32(h) != (uint32_t)key) return STAR_E_BLOB;
    size = star_le32(h + 8);
    if (size > buf_size || size < 8u + 8u) return STAR_E_SIZE;
    if (read(ctx, star_le32(h + 4), buf, size) != 0) return STAR_E_READ;
    if (star_crc32(0, r, size) != star_le32(h + 12)) return STAR_E_CRC;
    nl = star_le16(r + 4);
    if (star_le32(r) != (uint32_t)key || nl < 1u || nl > (uint32_t)STAR_MAX_LAYERS || r[6] > 30 ||
        r[7] > 30)
        return STAR_E_FORMAT;
    at = 8u + 8u * nl;
    if (at > size) return STAR_E_SIZE;
    prev = (uint32_t)STAR_INPUT_DIM;
    for (l = 0; l < nl; ++l) {
        const uint8_t *d = r + 8u + 8u * l;
        star_layer_t *L = &out->layers[l];
        const uint32_t in = star_le16(d), o = star_le16(d + 2);
        const int32_t sh = (int32_t)d[4] - (d[4] > 127 ? 256 : 0);
        const int32_t bs = (int32_t)d[5] - (d[5] > 127 ? 256 : 0);
        if (in != prev || o < 1u || o > (uint32_t)STAR_MAX_WIDTH || sh < -30 || sh > 60 || bs < 0 ||
            bs > 45 || d[6] > 1 || d[7] != 0)
            return STAR_E_FORMAT;
        if ((size - at) / 2u < (in + 1u) * o) return STAR_E_SIZE;
        L->w = buf + at / 2u;
        L->b = L->w + in * o;
        L->in = (int32_t)in;
        L->out = (int32_t)o;
        L->shift = sh;
        L->bias_shift = bs;
        L->tanh = (int32_t)d[6];
        at += 2u * (in + 1u) * o;
        prev = o;
    }
    if (at != size) return STAR_E_SIZE;
    if (prev != (uint32_t)STAR_OUTPUT_DIM) return STAR_E_FORMAT;
    {
        const uint16_t one = 1;
        if (*(const uint8_t *)&one != 1) { /* a big-endian target: the int16 in place */
            uint8_t *p = (uint8_t *)buf;
            for (l = 8u + 8u * nl; l + 1u < size; l += 2u) {
                const uint8_t c = p[l];
                p[l] = p[l + 1u];
                p[l + 1u] = c;
            }
        }
    }
    out->net.layers = out->layers;
    out->net.num_layers = (int32_t)nl;
    out->net.input_frac = (int32_t)r[6];
    out->net.output_frac = (int32_t)r[7];
    out->key = (int32_t)key;
    return 0;
}

/* A loaded network, int16 in and out (as star_infer_q_net). Stack: STAR_STACK_Q. */
static inline void star_infer_q_loaded(const star_loaded_t *n, const int16_t *x, int16_t *y) {
    star_run_q(&n->net, 1, x, y);
}

/* A loaded network, float in and out (as star_infer_net): 0, or -1 for a non-finite
 * input. Stack: STAR_STACK_F. */
static inline int star_infer_loaded(const star_loaded_t *n, const float *x, float *y) {
    return star_run_f(&n->net, 1, x, y);
}
// export: end

// export: selector
/* Weight selector (paper III-D), exact and without libm: the integer arithmetic of
 * cpp/include/star/selector.hpp and star.kinematics.task_space.partition_of, so that
 * every target, on every target machine and under any floating-point flags, gets the
 * partition the Python and C++ selectors give it (docs/embedded.md).
 *   - Sector k of P begins at the boundary direction star_sector_dir[k] = (sin, cos) of
 *     2 pi k / P times 2^52, integers (star.kinematics.task_space.sector_directions);
 *     it holds the azimuths phi = atan2(x, y) (from +y towards +x) from there to the next
 *     boundary. A point on a boundary belongs to the higher sector, the z axis (x = y =
 *     0) to sector 0.
 *   - (x, y) is scaled by the power of two that gives its larger coordinate 62 bits and
 *     truncated to integers (X, Y): the smaller coordinate loses what lies below 2^-62 of
 *     the larger (less than 2^-61 rad of direction). The side of boundary (s, c) is the
 *     sign of X c - Y s, exact in 128 bits; a binary search finds the sector.
 * -1 for NaN / inf input. Stack: a few words. */
typedef struct {
    uint64_t hi, lo;
} star_u128_t;

/* a b, exact (128 bits). */
static inline star_u128_t star_mul64(uint64_t a, uint64_t b) {
    const uint64_t m = 0xffffffffu;
    const uint64_t p00 = (a & m) * (b & m), p01 = (a & m) * (b >> 32);
    const uint64_t p10 = (a >> 32) * (b & m), p11 = (a >> 32) * (b >> 32);
    const uint64_t mid = (p00 >> 32) + (p01 & m) + (p10 & m);
    star_u128_t r;
    r.lo = (mid << 32) | (p00 & m);
    r.hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    return r;
}

/* -1, 0, 1: a < b, a = b, a > b. */
static inline int star_cmp128(star_u128_t a, star_u128_t b) {
    if (a.hi != b.hi) return a.hi < b.hi ? -1 : 1;
    if (a.lo != b.lo) return a.lo < b.lo ? -1 : 1;
    return 0;
}

/* |v| = m 2^(e - 1075): m < 2^53, e = max(biased exponent, 1); -1 for NaN / inf. */
static inline int star_split(double v, uint64_t *m, int32_t *e) {
    uint64_t u;
    int32_t be;
    memcpy(&u, &v, sizeof u);
    be = (int32_t)((u >> 52) & 0x7ffu);
    *m = 0u;
    *e = 1;
    if (be == 0x7ff) return -1;
    *m = (u & 0xfffffffffffffu) | (be != 0 ? (uint64_t)1 << 52 : 0u);
    *e = be != 0 ? be : 1;
    return (int)(u >> 63);
}

/* m 2^s truncated (s < 0: the bits shifted out are dropped). */
static inline uint64_t star_shift(uint64_t m, int32_t s) {
    if (s >= 0) return m << s;
    return s > -64 ? m >> -s : 0u;
}

/* (x, y) as the integers (X, Y) above; 0, or -1 for NaN / inf. */
static inline int star_quantize_xy(double x, double y, int64_t *X, int64_t *Y) {
    uint64_t mx, my;
    int32_t ex, ey, e;
    const int sx = star_split(x, &mx, &ex), sy = star_split(y, &my, &ey);
    if (sx < 0 || sy < 0) return -1;
    e = (ex > ey || (ex == ey && mx > my)) ? ex : ey; /* the exponent of the larger */
    *X = (int64_t)star_shift(mx, ex - e + 9);
    *Y = (int64_t)star_shift(my, ey - e + 9);
    if (sx) *X = -*X;
    if (sy) *Y = -*Y;
    return 0;
}

/* The sign of a c - b d, exact, for |a|, |b| < 2^63 and |c|, |d| < 2^63. */
static inline int star_cross_sign(int64_t a, int64_t c, int64_t b, int64_t d) {
    const int sl = (a > 0) - (a < 0), sc = (c > 0) - (c < 0);
    const int sb = (b > 0) - (b < 0), sd = (d > 0) - (d < 0);
    const int s1 = sl * sc, s2 = sb * sd;
    if (s1 != s2) return s1 > s2 ? 1 : -1;
    if (s1 == 0) return 0;
    return s1 * star_cmp128(star_mul64((uint64_t)(a < 0 ? -a : a), (uint64_t)(c < 0 ? -c : c)),
                            star_mul64((uint64_t)(b < 0 ? -b : b), (uint64_t)(d < 0 ? -d : d)));
}

/* 1 if (X, Y) (not both 0) lies at or past boundary k: phi >= 2 pi k / P. Each half
 * turn is decided by the half the point is in; inside one, by the side of the boundary. */
static inline int star_at_or_past(int64_t X, int64_t Y, int32_t k) {
    const int hp = (X > 0 || (X == 0 && Y > 0)) ? 0 : 1;
    const int hk = 2 * (int64_t)k < (int64_t)STAR_NUM_PARTITIONS ? 0 : 1;
    if (hp != hk) return hp > hk;
    return star_cross_sign(X, star_sector_dir[k][1], Y, star_sector_dir[k][0]) >= 0;
}

static inline int star_select_partition(double x, double y, double z) {
    int64_t X, Y;
    int32_t lo = 0, hi = STAR_NUM_PARTITIONS;
    uint64_t mz;
    int32_t ez;
    if (star_quantize_xy(x, y, &X, &Y) != 0 || star_split(z, &mz, &ez) < 0) return -1;
    if (X == 0 && Y == 0) return 0;
    while (hi - lo > 1) { /* boundary lo: at or past; boundary hi: not (hi = P: none) */
        const int32_t mid = lo + (hi - lo) / 2;
        if (star_at_or_past(X, Y, mid)) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return (int)lo;
}
// export: end

// export: network_selector
/* 1 if x^2 + y^2 < r^2 (r > 0), exact but for |x| and |y| truncated to multiples of 2^-62
 * of the power of two above r (2^-61 r at most): the inner actors' rule, the same as
 * star.kinematics.task_space.inside_radius. */
static inline int star_inside_radius(double x, double y, double r) {
    uint64_t mx, my, mr;
    int32_t ex, ey, er;
    star_u128_t s, rr;
    (void)star_split(r, &mr, &er);
    if (star_split(x, &mx, &ex) < 0 || star_split(y, &my, &ey) < 0) return 0;
    if (ex > er || ey > er) return 0; /* |x| or |y| >= the power of two above r */
    mx = star_shift(mx, ex - er + 9);
    my = star_shift(my, ey - er + 9);
    mr <<= 9;
    s = star_mul64(mx, mx);
    rr = star_mul64(my, my);
    s.hi += rr.hi;
    s.lo += rr.lo;
    if (s.lo < rr.lo) ++s.hi;
    return star_cmp128(s, star_mul64(mr, mr)) < 0;
}

/* The key of the network to load for target (x, y, z) (m): its partition i, or
 * STAR_NUM_PARTITIONS + i, the inner actor of partition i, where x^2 + y^2 < r_i^2 (the
 * numbering of star.pool.WeightPool.select); -1 for NaN / inf input. */
static inline int star_select_network(double x, double y, double z) {
    const int k = star_select_partition(x, y, z);
    int32_t j;
    if (k < 0) return -1;
    for (j = 0; j < STAR_NUM_INNER; ++j) {
        if (star_inner_partition[j] == (int32_t)k)
            return star_inside_radius(x, y, star_inner_r_xy[j]) ? STAR_NUM_PARTITIONS + k : k;
    }
    return k;
}
// export: end

// export: clip
static inline void star_clip_joints(float *q) {
    int j;
    for (j = 0; j < STAR_OUTPUT_DIM; ++j) {
        if (q[j] < star_joint_lo[j]) q[j] = star_joint_lo[j];
        if (q[j] > star_joint_hi[j]) q[j] = star_joint_hi[j];
    }
}
// export: end

// export: fk
/* Forward kinematics of the pool's robot, star.kinematics.robots' chain in double: the
 * position p (m, world frame) of the end-effector site the pool was trained for, at joint
 * angles q (rad, root to tip). ee = F_0 Rz(q_0) F_1 Rz(q_1) ... F_{n-1} Rz(q_{n-1}) tip,
 * F_k = (star_fk_rot[k], star_fk_trans[k]) placing joint k's frame (its z axis the hinge)
 * in the frame after joint k - 1. Needs libm (cos, sin). */
static inline void star_fk(const double *q, double *p) {
    int k, r;
    for (r = 0; r < 3; ++r) p[r] = star_fk_tip[r];
    for (k = STAR_OUTPUT_DIM - 1; k >= 0; --k) {
        const double c = cos(q[k]), s = sin(q[k]);
        const double v[3] = {c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]};
        for (r = 0; r < 3; ++r) {
            const double *m = star_fk_rot[k][r];
            p[r] = star_fk_trans[k][r] + (m[0] * v[0] + m[1] * v[1] + m[2] * v[2]);
        }
    }
}
// export: end
