/* The embedded inference engine of `star export` (python/star/hardware/export.py).
 *
 * This is the C99 code of every exported header: the fixed-point helpers, the tanh
 * unit, the inference functions, the weight selectors, the joint clipping and the
 * robot's forward kinematics. The exporter writes one self-contained header from it: the
 * network's data (formats as macros, weight arrays, layer and network tables, the tanh
 * coefficients, joint limits, the robot's kinematic chain, the inner actors' table),
 * generated, with the sections of this file between them.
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
 *   - The tanh coefficients are not written here: the exporter emits star_tanh_coef
 *     from star._core.tanh_coefficients(), the table of cpp/include/star/tanh_unit.hpp.
 *     The segment shift (11) and the coefficients' extra bits (2) of the tanh unit are
 *     the literals of star_tanh_q15 (tests/test_export.py pins the unit to the core's
 *     on all 65536 inputs).
 */
#include <math.h>
#include <stdint.h>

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
#define STAR_NUM_PARTITIONS 1
#define STAR_NUM_INNER 1
static const int16_t star_stub_w[1] = {16384};
static const int16_t star_stub_b[1] = {0};
static const star_layer_t star_stub_layers[1] = {{star_stub_w, star_stub_b, 1, 1, 14, 0, 0}};
static const star_network_t star_networks[STAR_NUM_NETWORKS] = {{star_stub_layers, 1, 12, 12},
                                                                {star_stub_layers, 1, 12, 12}};
static const int16_t star_tanh_coef[5][16] = {{0}};
static const int32_t star_inner_partition[1] = {0};
static const double star_inner_r_xy[1] = {0.1};
static const float star_joint_lo[STAR_OUTPUT_DIM] = {-1.0f};
static const float star_joint_hi[STAR_OUTPUT_DIM] = {1.0f};
static const double star_fk_rot[STAR_OUTPUT_DIM][3][3] = {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
static const double star_fk_trans[STAR_OUTPUT_DIM][3] = {{0, 0, 0.1}};
static const double star_fk_tip[3] = {0.2, 0, 0};

// export: engine
static inline int16_t star_sat16(int64_t v) {
    return (int16_t)(v > 32767 ? 32767 : (v < -32768 ? -32768 : v));
}

/* sat16(floor((acc + 2^(s-1)) / 2^s)) for s > 0 (round half up), acc for s = 0,
 * acc * 2^-s for s < 0 (clamped first: it saturates anyway). */
static inline int16_t star_requantize(int64_t acc, int32_t s) {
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
    p = star_tanh_coef[4][s];
    for (k = 3; k >= 1; --k) p = star_tanh_coef[k][s] + star_mulhrs(t, p);
    y = star_tanh_coef[0][s] + (star_mulhrs(t, p) >> 2);
    return (int16_t)(z < 0 ? -y : y);
}

static inline void star_layer(const star_layer_t *L, const int16_t *x, int16_t *y) {
    int32_t o, i;
    for (o = 0; o < L->out; ++o) {
        const int16_t *w = L->w + (int64_t)o * L->in;
        int64_t acc = (int64_t)L->b[o] * ((int64_t)1 << L->bias_shift);
        int16_t z;
        for (i = 0; i < L->in; ++i) acc += (int32_t)w[i] * (int32_t)x[i];
        z = star_requantize(acc, L->shift);
        y[o] = L->tanh ? star_tanh_q15(z) : z;
    }
}

/* Network k: int16 input (Q.input_frac) -> int16 output (Q.output_frac).
 * Returns 0, or -1 if k is out of range. Stack: 2 x STAR_MAX_WIDTH int16. */
static inline int star_infer_q_net(int k, const int16_t *x, int16_t *y) {
    int16_t buf[2][STAR_MAX_WIDTH];
    const star_network_t *net;
    const int16_t *cur = x;
    int32_t l;
    if (k < 0 || k >= STAR_NUM_NETWORKS) return -1;
    net = &star_networks[k];
    for (l = 0; l < net->num_layers; ++l) {
        int16_t *dst = (l + 1 == net->num_layers) ? y : buf[l % 2];
        star_layer(&net->layers[l], cur, dst);
        cur = dst;
    }
    return 0;
}

/* sat16(floor(x * 2^frac + 0.5)) in double, without libm; -1 for NaN / inf. */
static inline int star_quantize_input(float x, int32_t frac, int16_t *q) {
    const double v = (double)x * (double)((int64_t)1 << frac);
    if (!(v - v == 0.0)) return -1;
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

/* Network k, float in and out (exact conversions). 0, or -1 (bad k / non-finite input). */
static inline int star_infer_net(int k, const float *x, float *y) {
    int16_t xq[STAR_INPUT_DIM], yq[STAR_OUTPUT_DIM];
    int32_t i;
    float scale;
    if (k < 0 || k >= STAR_NUM_NETWORKS) return -1;
    for (i = 0; i < STAR_INPUT_DIM; ++i) {
        if (star_quantize_input(x[i], star_networks[k].input_frac, &xq[i]) != 0) return -1;
    }
    (void)star_infer_q_net(k, xq, yq);
    scale = 1.0f / (float)((int64_t)1 << star_networks[k].output_frac);
    for (i = 0; i < STAR_OUTPUT_DIM; ++i) y[i] = (float)yq[i] * scale;
    return 0;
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

// export: selector
/* Weight selector (paper III-D), the arithmetic of cpp/include/star/selector.hpp:
 * phi = atan2(x, y) in [0, 2 pi) (0 on the z axis), sector floor(phi / (2 pi / P)),
 * the higher sector on a boundary; -1 for NaN / inf input. Needs libm (-lm). */
static inline int star_select_partition(double x, double y, double z) {
    const double two_pi = 6.283185307179586476925286766559;
    const double width = two_pi / (double)STAR_NUM_PARTITIONS;
    double phi, k;
    if (!(x - x == 0.0) || !(y - y == 0.0) || !(z - z == 0.0)) return -1;
    if (x == 0.0 && y == 0.0) {
        phi = 0.0;
    } else {
        phi = atan2(x, y);
        if (phi < 0.0) phi += two_pi;
        if (!(phi < two_pi) || phi == 0.0) phi = 0.0;
    }
    k = floor(phi / width);
    if (k >= (double)STAR_NUM_PARTITIONS) return STAR_NUM_PARTITIONS - 1;
    return (int)k;
}
// export: end

// export: network_selector
/* The network to load for target (x, y, z) (m): its partition, or that partition's inner
 * actor where hypot(x, y) < its radius; -1 for NaN / inf input. Needs libm (-lm). */
static inline int star_select_network(double x, double y, double z) {
    int k = star_select_partition(x, y, z), j;
    if (k < 0) return -1;
    for (j = 0; j < STAR_NUM_INNER; ++j) {
        if (star_inner_partition[j] == k)
            return hypot(x, y) < star_inner_r_xy[j] ? STAR_NUM_PARTITIONS + j : k;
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
