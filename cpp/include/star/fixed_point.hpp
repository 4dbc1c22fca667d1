// Fixed-point arithmetic of STAR's int16 datapath (see docs/fixed_point.md).
//
// Formats. A value v is stored as the int16 q with v = q * 2^-f, where f is
// the number of fractional bits ("Qm.f", m = 15 - f integer bits). Every scale
// is a power of two, chosen per layer:
//   - network input        Q(15-fi).fi   fi = input_frac, calibrated on samples
//   - weights of layer l   Q(15-fw).fw   fw = weight_frac[l], from max |W_l|
//   - biases of layer l    Q(15-fb).fb   fb = bias_frac[l], from max |b_l|
//   - hidden pre-activation  Q3.12      (the tanh unit's input format, fixed)
//   - hidden activation      Q0.15      (the tanh unit's output format, fixed)
//   - network output       Q(15-fo).fo   fo = output_frac, calibrated on samples
// Weights are symmetric: -32768 is never used, so |w| <= 32767.
//
// Arithmetic of one layer, exact and order independent:
//   acc   = sum_i w[o][i] * x[i]  +  b[o] * 2^(fx + fw - fb)     (int64, exact)
//   y[o]  = sat16(round_shift(acc, fx + fw - f_next))
// with round_shift(a, s) = floor((a + 2^(s-1)) / 2^s) for s > 0 ("round half
// up": ties go towards +infinity), a for s = 0, and a * 2^-s for s < 0;
// sat16 clamps to [-32768, 32767]. Nothing ever wraps around.
//
// Float input is quantised with the same rule: q = sat16(floor(x * 2^fi + 0.5)),
// computed in double, which is exact for every float32 x (see quantize_input).
#pragma once

#include <cstdint>
#include <limits>

namespace star {

// Fixed formats of the hardware tanh unit.
inline constexpr int kTanhInFrac = 12;  // pre-activation entering tanh: Q3.12
inline constexpr int kHiddenFrac = 15;  // activation leaving tanh:      Q0.15

// Range every stored fractional-bit count must lie in.
inline constexpr int kMinFrac = 0;
inline constexpr int kMaxFrac = 30;
// Largest left shift applied to a bias (b * 2^(fx + fw - fb)); keeps |acc| < 2^56.
inline constexpr int kMaxBiasShift = 40;
// Largest fan-in of a layer; with |w x| < 2^30 the product sum stays below 2^54.
inline constexpr int kMaxFanIn = 1 << 24;

inline constexpr std::int16_t kInt16Min = std::numeric_limits<std::int16_t>::min();
inline constexpr std::int16_t kInt16Max = std::numeric_limits<std::int16_t>::max();
inline constexpr std::int16_t kWeightMin = -32767;  // symmetric weights

static_assert((-1 >> 1) == -1, "STAR's fixed point needs arithmetic right shift of signed values");
static_assert((static_cast<std::int64_t>(-5) >> 1) == -3, "arithmetic right shift required");

// Clamp to the int16 range.
inline constexpr std::int16_t saturate_int16(std::int64_t v) noexcept {
  return v > kInt16Max ? kInt16Max : (v < kInt16Min ? kInt16Min : static_cast<std::int16_t>(v));
}

// floor((a + 2^(s-1)) / 2^s) for s >= 1: round to nearest, ties towards +inf.
// Needs |a| + 2^(s-1) < 2^63, which the layer bounds above guarantee.
inline constexpr std::int64_t round_shift_right(std::int64_t a, int s) noexcept {
  return (a + (static_cast<std::int64_t>(1) << (s - 1))) >> s;
}

// The requantisation step: accumulator with s more fractional bits than the
// target format -> saturated int16. s < 0 scales up (exactly) before saturating.
inline constexpr std::int16_t requantize(std::int64_t acc, int s) noexcept {
  if (s > 0) return saturate_int16(round_shift_right(acc, s));
  if (s == 0) return saturate_int16(acc);
  // Scaling up: anything beyond +-2^31 saturates anyway, so clamp first and
  // the product (at most 2^31 * 2^30) cannot overflow int64.
  constexpr std::int64_t lim = static_cast<std::int64_t>(1) << 31;
  const std::int64_t c = acc > lim ? lim : (acc < -lim ? -lim : acc);
  return saturate_int16(c * (static_cast<std::int64_t>(1) << (-s)));
}

// 2^f as a double, exactly, for f in [0, 62].
inline constexpr double pow2(int f) noexcept {
  return static_cast<double>(static_cast<std::int64_t>(1) << f);
}

// Result of quantize_input.
enum class QuantizeResult : int { ok = 0, not_finite = 1 };

// q = sat16(floor(x * 2^frac + 0.5)), frac in [kMinFrac, kMaxFrac]. x * 2^frac
// is exact in double, and so is the + 0.5 whenever it can matter (|x 2^frac|
// < 2^15 and x has a 24-bit significand), so this is exactly "round half up"
// for float32 input. The floor is done without libm. NaN and +-inf are refused.
inline QuantizeResult quantize_input(float x, int frac, std::int16_t* q) noexcept {
  const double v = static_cast<double>(x) * pow2(frac);
  if (!(v - v == 0.0)) return QuantizeResult::not_finite;  // NaN or inf
  if (v >= 32767.0) {
    *q = kInt16Max;
  } else if (v <= -32768.0) {
    *q = kInt16Min;
  } else {
    const double t = v + 0.5;
    auto i = static_cast<std::int32_t>(t);  // truncates towards zero
    if (static_cast<double>(i) > t) --i;    // -> floor
    *q = static_cast<std::int16_t>(i);
  }
  return QuantizeResult::ok;
}

// q * 2^-frac in float32 (exact: q has 16 bits, the scale is a power of two).
inline float dequantize(std::int16_t q, int frac) noexcept {
  return static_cast<float>(q) * (1.0f / static_cast<float>(pow2(frac)));
}

}  // namespace star
