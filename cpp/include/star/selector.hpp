// Weight selector of STAR section III-D: which azimuth sector a target lies in, and
// whether it lies inside a sector's inner-actor radius.
//
// Exact integer arithmetic on the coordinates' bit patterns, no libm and no
// floating-point rounding, so that every platform and every compiler flag picks the
// same sector for every point (docs/embedded.md). The same arithmetic is in
// python/star/kinematics/task_space.py (partition_of, sector_directions, inside_radius)
// and the exported C header (cpp/embedded/star_engine.c); tests/test_selector.py pins
// the three together, boundary points included.
//
//   - Boundary k of P is the direction (sin, cos)(2 pi k / P) * 2^52, rounded to
//     integers, computed with integers only (sector_direction). Sector k holds the
//     azimuths phi = atan2(x, y) (from +y towards +x) from boundary k up to boundary
//     k + 1; a point on a boundary goes to the higher sector, the z axis (x = y = 0) to
//     sector 0.
//   - (x, y) is scaled by the power of two that gives the larger coordinate 62 bits and
//     truncated to integers; the side of a boundary is the sign of a 128-bit cross
//     product.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace star {

inline constexpr double kTwoPi = 6.283185307179586476925286766559;

// Result of partition_of when the input is not usable (non-finite coordinate
// or P < 1). A real-time caller checks for it instead of catching exceptions.
inline constexpr std::int32_t kInvalidPartition = -1;

// Azimuth phi = atan2(x, y) in [0, 2*pi), metres in, radians out. Measured from
// +y towards +x, so an arm facing +x looks along phi = pi/2 (paper Eq. (1)).
// Not used by the selector (which needs no libm); for plots and diagnostics.
inline double azimuth(double x, double y) {
  // On the z axis atan2 depends on the zeros' signs (atan2(-0, -0) = -pi); the
  // azimuth is undefined there, so pin it to 0.
  if (!(x < 0.0 || x > 0.0) && !(y < 0.0 || y > 0.0)) return 0.0;
  double phi = std::atan2(x, y);
  if (phi < 0.0) phi += kTwoPi;
  // -0.0 and values that round up to 2*pi after the shift fold back to 0.
  if (!(phi < kTwoPi) || !(phi > 0.0)) phi = 0.0;
  return phi;
}

namespace selector_detail {

struct U128 {
  std::uint64_t hi, lo;
};

inline U128 mul64(std::uint64_t a, std::uint64_t b) {
  const std::uint64_t m = 0xffffffffu;
  const std::uint64_t p00 = (a & m) * (b & m), p01 = (a & m) * (b >> 32);
  const std::uint64_t p10 = (a >> 32) * (b & m), p11 = (a >> 32) * (b >> 32);
  const std::uint64_t mid = (p00 >> 32) + (p01 & m) + (p10 & m);
  return {p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32), (mid << 32) | (p00 & m)};
}

inline int cmp128(U128 a, U128 b) {
  if (a.hi != b.hi) return a.hi < b.hi ? -1 : 1;
  if (a.lo != b.lo) return a.lo < b.lo ? -1 : 1;
  return 0;
}

// floor(a b / 2^62)
inline std::uint64_t mul_q62(std::uint64_t a, std::uint64_t b) {
  const U128 p = mul64(a, b);
  return (p.hi << 2) | (p.lo >> 62);
}

// |v| = m 2^(e - 1075), m < 2^53, e = max(biased exponent, 1). Returns the sign bit,
// or -1 for NaN / inf.
inline int split(double v, std::uint64_t& m, std::int32_t& e) {
  std::uint64_t u;
  std::memcpy(&u, &v, sizeof u);
  const auto be = static_cast<std::int32_t>((u >> 52) & 0x7ffu);
  m = 0u;
  e = 1;
  if (be == 0x7ff) return -1;
  m = (u & 0xfffffffffffffu) | (be != 0 ? std::uint64_t{1} << 52 : 0u);
  e = be != 0 ? be : 1;
  return static_cast<int>(u >> 63);
}

inline std::uint64_t shift(std::uint64_t m, std::int32_t s) {
  if (s >= 0) return m << s;
  return s > -64 ? m >> -s : 0u;
}

// The sign of a c - b d, exact.
inline int cross_sign(std::int64_t a, std::int64_t c, std::int64_t b, std::int64_t d) {
  auto sg = [](std::int64_t v) { return (v > 0) - (v < 0); };
  auto mag = [](std::int64_t v) { return static_cast<std::uint64_t>(v < 0 ? -v : v); };
  const int s1 = sg(a) * sg(c), s2 = sg(b) * sg(d);
  if (s1 != s2) return s1 > s2 ? 1 : -1;
  if (s1 == 0) return 0;
  return s1 * cmp128(mul64(mag(a), mag(c)), mul64(mag(b), mag(d)));
}

}  // namespace selector_detail

// A sector boundary: (sin, cos)(2 pi k / P) * 2^52 as integers (x and y components).
struct SectorDirection {
  std::int64_t s, c;
};

// Boundary k of P (0 <= k < P, 1 <= P < 2^31), integers only: the angle reduced to an
// eighth of a turn, then the sine and cosine series (9 terms) in Q2.62, rounded to
// Q.52. Within 2^-53 of the true direction (tests/test_selector.py).
inline SectorDirection sector_direction(std::int32_t k, std::int32_t P) {
  using selector_detail::mul_q62;
  constexpr std::uint64_t kOne = std::uint64_t{1} << 62;
  constexpr std::uint64_t kPi4 = 3622009729038561421u;  // round(pi / 4 * 2^62)
  const std::int64_t o = (8 * static_cast<std::int64_t>(k)) / P;
  const std::int64_t u = 8 * static_cast<std::int64_t>(k) - o * P;
  const auto v = static_cast<std::uint64_t>(o % 2 == 1 ? P - u : u);
  const auto Pu = static_cast<std::uint64_t>(P);
  const std::uint64_t q1 = (v << 31) / Pu, r1 = (v << 31) % Pu;
  const std::uint64_t t = (q1 << 31) | ((r1 << 31) / Pu);  // floor(v 2^62 / P)
  const std::uint64_t theta = mul_q62(t, kPi4);
  const std::uint64_t th2 = mul_q62(theta, theta);
  std::uint64_t fs = kOne, fc = kOne;
  for (std::uint64_t n = 9; n >= 1; --n) {
    fs = kOne - mul_q62(th2, fs) / ((2 * n) * (2 * n + 1));
    fc = kOne - mul_q62(th2, fc) / ((2 * n - 1) * (2 * n));
  }
  const auto s = static_cast<std::int64_t>((mul_q62(theta, fs) + 512u) >> 10);
  const auto c = static_cast<std::int64_t>((fc + 512u) >> 10);
  const bool odd = o % 2 == 1;
  const std::int64_t sg = odd ? c : s, cg = odd ? s : c;
  switch (o / 2) {
    case 0:
      return {sg, cg};
    case 1:
      return {cg, -sg};
    case 2:
      return {-sg, -cg};
    default:
      return {-cg, sg};
  }
}

// (x, y) scaled by the power of two that gives the larger coordinate 62 bits,
// truncated to integers. False for NaN / inf.
inline bool quantize_xy(double x, double y, std::int64_t& X, std::int64_t& Y) {
  using namespace selector_detail;
  std::uint64_t mx, my;
  std::int32_t ex, ey;
  const int sx = split(x, mx, ex), sy = split(y, my, ey);
  if (sx < 0 || sy < 0) return false;
  const std::int32_t e = (ex > ey || (ex == ey && mx > my)) ? ex : ey;
  X = static_cast<std::int64_t>(shift(mx, ex - e + 9));
  Y = static_cast<std::int64_t>(shift(my, ey - e + 9));
  if (sx) X = -X;
  if (sy) Y = -Y;
  return true;
}

// phi >= 2 pi k / P for a quantised point (X, Y), not both 0, boundary d = direction k.
inline bool at_or_past(std::int64_t X, std::int64_t Y, std::int32_t k, std::int32_t P,
                       SectorDirection d) {
  const int hp = (X > 0 || (X == 0 && Y > 0)) ? 0 : 1;
  const int hk = 2 * static_cast<std::int64_t>(k) < P ? 0 : 1;
  if (hp != hk) return hp > hk;
  return selector_detail::cross_sign(X, d.c, Y, d.s) >= 0;
}

inline bool finite_bits(double v) {
  std::uint64_t u;
  std::memcpy(&u, &v, sizeof u);
  return ((u >> 52) & 0x7ffu) != 0x7ffu;
}

// The boundaries of one P, computed once (P entries of 16 bytes), for many points.
class SectorTable {
 public:
  explicit SectorTable(std::int32_t P) : P_(P) {
    dirs_.reserve(static_cast<std::size_t>(P));
    for (std::int32_t k = 0; k < P; ++k) dirs_.push_back(sector_direction(k, P));
  }
  std::int32_t P() const { return P_; }
  const SectorDirection& operator[](std::int32_t k) const {
    return dirs_[static_cast<std::size_t>(k)];
  }
  // partition_of(x, y, z, P), by the table.
  std::int32_t partition(double x, double y, double z) const {
    return search(x, y, z, P_, [this](std::int32_t k) { return (*this)[k]; });
  }

  template <class Dir>
  static std::int32_t search(double x, double y, double z, std::int32_t P, Dir dir) {
    std::int64_t X, Y;
    if (P < 1 || !quantize_xy(x, y, X, Y) || !finite_bits(z)) return kInvalidPartition;
    if (X == 0 && Y == 0) return 0;
    std::int32_t lo = 0, hi = P;  // boundary lo: at or past; boundary hi: ahead (P: none)
    while (hi - lo > 1) {
      const std::int32_t mid = lo + (hi - lo) / 2;
      if (at_or_past(X, Y, mid, P, dir(mid))) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    return lo;
  }

 private:
  std::int32_t P_;
  std::vector<SectorDirection> dirs_;
};

// Index in [0, P) of the equal azimuth sector that holds (x, y, z), metres (the
// boundaries computed on the way; SectorTable keeps them for many points). On a
// boundary the higher sector wins; the paper allows either, since both networks cover
// it. Points on the z axis (x = y = 0), the origin included, go to sector 0. Returns
// kInvalidPartition for NaN / inf input or P < 1.
inline std::int32_t partition_of(double x, double y, double z, std::int32_t P) {
  return SectorTable::search(x, y, z, P, [P](std::int32_t k) { return sector_direction(k, P); });
}

// x^2 + y^2 < r^2 (r > 0, m), exact after truncating |x| and |y| to multiples of 2^-62 of
// the power of two above r: the inner actors' rule. False for NaN / inf.
inline bool inside_radius(double x, double y, double r) {
  using namespace selector_detail;
  std::uint64_t mx, my, mr;
  std::int32_t ex, ey, er;
  if (split(r, mr, er) < 0 || split(x, mx, ex) < 0 || split(y, my, ey) < 0) return false;
  if (ex > er || ey > er) return false;
  mx = shift(mx, ex - er + 9);
  my = shift(my, ey - er + 9);
  mr <<= 9;
  U128 s = mul64(mx, mx);
  const U128 t = mul64(my, my);
  s.hi += t.hi;
  s.lo += t.lo;
  if (s.lo < t.lo) ++s.hi;
  return cmp128(s, mul64(mr, mr)) < 0;
}

}  // namespace star
