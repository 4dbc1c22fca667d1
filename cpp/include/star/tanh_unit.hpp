// Hardware-style tanh of STAR's int16 datapath: a piecewise polynomial, integer
// only (no libm, no floating point at run time), 80 int16 coefficients.
//
// Input  z: int16 in Q3.12 (z / 4096, so [-8, 8)); output: int16 in Q0.15.
// For a = min(|z|, 32767): segment s = a >> 11 (16 segments of 2048 codes,
// 0.5 wide) and the place in it t = ((a & 2047) << 5) - 2^15 (Q0.15 in
// [-1, 1)); then a degree-4 Horner evaluation in int16 with the rounding
// multiply m(x, y) = (x y + 2^14) >> 15 (exactly vpmulhrsw):
//   p = C4[s];  p = C3[s] + m(t, p);  p = C2[s] + m(t, p);  p = C1[s] + m(t, p)
//   y = C0[s] + (m(t, p) >> 2)            (C1..C4 carry 2 extra bits)
//   tanh_q15(z) = sign(z) y
// Every intermediate sum fits int16 and y <= 32767 for every input; the unit
// is exactly odd, monotone, 0 at 0 and +-32767 from |x| = 5.5 on.
// Maximum error over all 65536 inputs against tanh of the exact input value,
// max |tanh_q15(z) / 32768 - tanh(z / 4096)| = 3.284e-05 (1.076 LSB of Q0.15),
// measured by tests/test_quantize.py::test_tanh_unit_error and by
// cpp/tests/test_core.cpp (which prints it).
//
// Why a polynomial and not a table with interpolation (the earlier unit, 513
// entries, 1.22 LSB): 16 entries per coefficient are one register-resident
// byte shuffle (vpshufb) away in the vector kernels, where a 513-entry table
// needs gathers, and the polynomial is also the more accurate. The
// coefficients come from experiments/tanh/fit_tanh_poly.py (a minimax fit per
// segment, then an exhaustive search of the integers around it for the
// smallest error with a monotone output). This is the one literal:
// python/star/hardware/quantize.py and the exported C header read it through
// star._core.tanh_coefficients().
#pragma once

#include <array>
#include <cstdint>

namespace star {

inline constexpr int kTanhSegments = 16;
inline constexpr int kTanhDegree = 4;
inline constexpr int kTanhSegmentShift = 11;  // 2048 Q3.12 codes per segment
inline constexpr int kTanhExtraBits = 2;      // of C1..C4 (and of the Horner sum)
// The measured maximum absolute error of tanh_q15 (see above).
inline constexpr double kTanhMaxAbsError = 3.284e-05;

// kTanhCoef[k][s]: coefficient C_k of segment s.
// clang-format off
inline constexpr std::int16_t kTanhCoef[kTanhDegree + 1][kTanhSegments] = {
    {8026, 20813, 27797, 30847, 32048, 32502, 32670, 32732, 32755, 32763, 32766, 32767, 32767, 32767, 32767, 32767},
    {30799, 19553, 9189, 3729, 1425, 529, 198, 71, 25, 8, 2, 0, 0, 0, 0, 0},
    {-1887, -3105, -1950, -873, -344, -137, -47, -16, -7, 3, 6, 0, 0, 0, 0, 0},
    {-514, 74, 219, 130, 55, 26, 6, 5, 4, 3, 3, 0, 0, 0, 0, 0},
    {70, 51, -5, -16, -9, 1, -2, -2, 1, -3, -4, 0, 0, 0, 0, 0}};
// clang-format on

namespace detail {
// vpmulhrsw on one lane: (x y + 2^14) >> 15 (x = y = -32768 never occurs here).
inline constexpr std::int32_t mulhrs16(std::int32_t x, std::int32_t y) noexcept {
  return (x * y + (1 << 14)) >> 15;
}
}  // namespace detail

// tanh of a Q3.12 value, as Q0.15.
inline constexpr std::int16_t tanh_q15(std::int16_t z) noexcept {
  std::int32_t a = z < 0 ? -static_cast<std::int32_t>(z) : static_cast<std::int32_t>(z);
  a = a > 32767 ? 32767 : a;
  const std::int32_t s = a >> kTanhSegmentShift;
  const std::int32_t t =
      ((a & ((1 << kTanhSegmentShift) - 1)) << (15 - kTanhSegmentShift + 1)) - 32768;
  std::int32_t p = kTanhCoef[kTanhDegree][s];
  for (int k = kTanhDegree - 1; k >= 1; --k) p = kTanhCoef[k][s] + detail::mulhrs16(t, p);
  const std::int32_t y = kTanhCoef[0][s] + (detail::mulhrs16(t, p) >> kTanhExtraBits);
  return static_cast<std::int16_t>(z < 0 ? -y : y);
}

// tanh_q15 of every int16 input, at z + 32768: filled from tanh_q15 on first
// use (128 KB, thread-safe), for the scalar kernels. A lookup costs 0.6-0.8 ns
// a value there against 4.5 ns for the polynomial (Zen 3, scalar code); the
// vector kernels compute the polynomial instead (3.5 ns per 16 values).
inline const std::int16_t* tanh_q15_table() noexcept {
  static const std::array<std::int16_t, 65536> table = [] {
    std::array<std::int16_t, 65536> t{};
    for (int z = -32768; z <= 32767; ++z) t[std::size_t(z + 32768)] = tanh_q15(std::int16_t(z));
    return t;
  }();
  return table.data();
}
inline std::int16_t tanh_q15_lookup(const std::int16_t* table, std::int16_t z) noexcept {
  return table[std::size_t(std::int32_t(z) + 32768)];
}

}  // namespace star
