// C++ tests of the accelerator core: fixed point (rounding, saturation), the
// tanh unit, the int16 kernels against the plain reference loops, the fp32
// network, hardware-spec validation and the emulator's residency, tiling and
// cost accounting. No framework (CHECK: cpp/tests/check.hpp). CMake builds it
// several ways: the build's SIMD kernels, STAR_NO_SIMD (the scalar fallback),
// the 16-sample int16 layout and this machine's own instruction set.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "check.hpp"
#include "star/star.hpp"

// Runs f, which must throw std::invalid_argument mentioning `needle`.
template <class F>
static bool throws_with(F&& f, const std::string& needle) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    if (std::string(e.what()).find(needle) != std::string::npos) return true;
    std::printf("  message without '%s': %s\n", needle.c_str(), e.what());
    return false;
  }
  std::printf("  no exception (expected one mentioning '%s')\n", needle.c_str());
  return false;
}

// ---------------------------------------------------------------- fixed point

static void test_rounding() {
  using star::round_shift_right;
  // Ties go towards +infinity; everything else to nearest.
  CHECK(round_shift_right(5, 1) == 3);    // 2.5  -> 3
  CHECK(round_shift_right(-5, 1) == -2);  // -2.5 -> -2
  CHECK(round_shift_right(3, 1) == 2);    // 1.5  -> 2
  CHECK(round_shift_right(-3, 1) == -1);  // -1.5 -> -1
  CHECK(round_shift_right(7, 2) == 2);    // 1.75 -> 2
  CHECK(round_shift_right(-7, 2) == -2);  // -1.75 -> -2
  CHECK(round_shift_right(5, 2) == 1);    // 1.25 -> 1
  CHECK(round_shift_right(-5, 2) == -1);  // -1.25 -> -1
  CHECK(round_shift_right(-6, 2) == -1);  // -1.5 -> -1
  CHECK(round_shift_right(-1, 1) == 0);   // -0.5 -> 0
  CHECK(round_shift_right(1, 1) == 1);    // 0.5 -> 1
  // Against floor(a / 2^s + 1/2) in long double for a spread of values.
  std::mt19937_64 rng(3);
  for (int i = 0; i < 20000; ++i) {
    const int s = 1 + int(rng() % 40);
    const auto a = static_cast<std::int64_t>(rng() >> 9) - (std::int64_t(1) << 54);
    const long double q = std::floor(static_cast<long double>(a) / std::ldexp(1.0L, s) + 0.5L);
    CHECK(round_shift_right(a, s) == static_cast<std::int64_t>(q));
  }
  // requantize: s = 0 passes through, s < 0 scales up exactly, both saturate.
  CHECK(star::requantize(1234, 0) == 1234);
  CHECK(star::requantize(3, -2) == 12);
  CHECK(star::requantize(-3, -2) == -12);
  CHECK(star::requantize(8192, -2) == 32767);
  CHECK(star::requantize(-8192, -2) == -32768);
  CHECK(star::requantize(-8193, -2) == -32768);
  CHECK(star::requantize(std::int64_t(1) << 40, -30) == 32767);  // clamp before scaling
  CHECK(star::requantize(-(std::int64_t(1) << 40), -30) == -32768);
  CHECK(star::requantize(1, -30) == 32767);
  CHECK(star::requantize(0, -30) == 0);
}

static void test_saturation() {
  CHECK(star::saturate_int16(32767) == 32767);
  CHECK(star::saturate_int16(32768) == 32767);
  CHECK(star::saturate_int16(-32768) == -32768);
  CHECK(star::saturate_int16(-32769) == -32768);
  CHECK(star::saturate_int16(std::numeric_limits<std::int64_t>::max()) == 32767);
  CHECK(star::saturate_int16(std::numeric_limits<std::int64_t>::min()) == -32768);
  // Requantisation saturates instead of wrapping: (32767.5 + ...) -> 32767.
  CHECK(star::requantize((std::int64_t(32767) << 10) + 511, 10) == 32767);
  CHECK(star::requantize((std::int64_t(32767) << 10) + 512, 10) ==
        32767);  // rounds to 32768 -> 32767
  CHECK(star::requantize((std::int64_t(40000) << 10), 10) == 32767);
  CHECK(star::requantize(-(std::int64_t(40000) << 10), 10) == -32768);
  CHECK(star::requantize(-(std::int64_t(32768) << 10) - 512, 10) == -32768);  // -32768.5 -> -32768
  CHECK(star::requantize(-(std::int64_t(32768) << 10) - 513, 10) == -32768);
}

static void test_quantize_input() {
  std::int16_t q = 0;
  auto Q = [&](float x, int f) {
    CHECK(star::quantize_input(x, f, &q) == star::QuantizeResult::ok);
    return q;
  };
  CHECK(Q(0.0f, 12) == 0);
  CHECK(Q(-0.0f, 12) == 0);
  CHECK(Q(1.0f, 12) == 4096);
  CHECK(Q(0.5f / 4096, 12) == 1);    // tie -> up
  CHECK(Q(-0.5f / 4096, 12) == 0);   // tie -> up (towards +inf)
  CHECK(Q(-1.5f / 4096, 12) == -1);  // tie -> up
  CHECK(Q(1.4999f / 4096, 12) == 1);
  CHECK(Q(7.9996f, 12) == 32766);  // 32766.36 -> 32766
  CHECK(Q(7.9998f, 12) == 32767);  // 32767.18: at the top, saturates
  CHECK(Q(8.0f, 12) == 32767);     // saturates
  CHECK(Q(1e30f, 12) == 32767);
  CHECK(Q(-8.0f, 12) == -32768);
  CHECK(Q(-8.0001f, 12) == -32768);
  CHECK(Q(-1e30f, 12) == -32768);
  CHECK(Q(0.49999997f, 0) == 0);  // largest float below 0.5
  CHECK(Q(0.5f, 0) == 1);
  CHECK(Q(-0.5f, 0) == 0);
  CHECK(Q(32766.5f, 0) == 32767);
  CHECK(Q(std::numeric_limits<float>::denorm_min(), 30) == 0);
  CHECK(Q(-std::numeric_limits<float>::denorm_min(), 30) == 0);
  CHECK(star::quantize_input(std::nanf(""), 12, &q) == star::QuantizeResult::not_finite);
  CHECK(star::quantize_input(std::numeric_limits<float>::infinity(), 12, &q) ==
        star::QuantizeResult::not_finite);
  CHECK(star::quantize_input(-std::numeric_limits<float>::infinity(), 0, &q) ==
        star::QuantizeResult::not_finite);
  CHECK(star::dequantize(-32768, 15) == -1.0f);
  CHECK(star::dequantize(1, 30) == std::ldexp(1.0f, -30));
}

// ---------------------------------------------------------------- tanh unit

// Every input's Horner sums fit int16 (what lets the vector unit compute
// them in 16-bit lanes) and the output stays in 0..32767.
static bool tanh_sums_fit_int16() {
  for (std::int32_t a = 0; a <= 32767; ++a) {
    const std::int32_t s = a >> star::kTanhSegmentShift;
    const std::int32_t t = ((a & 2047) << 5) - 32768;
    std::int32_t p = star::kTanhCoef[star::kTanhDegree][s];
    for (int k = star::kTanhDegree - 1; k >= 1; --k) {
      p = star::kTanhCoef[k][s] + star::detail::mulhrs16(t, p);
      if (p < -32767 || p > 32767) return false;
    }
    const std::int32_t y = star::kTanhCoef[0][s] + (star::detail::mulhrs16(t, p) >> 2);
    if (y < 0 || y > 32767) return false;
  }
  return true;
}

static void test_tanh_unit() {
  CHECK(tanh_sums_fit_int16());
  double max_err = 0.0;
  int worst = 0;
  bool odd = true, monotone = true;
  std::int16_t prev = star::tanh_q15(-32768);
  for (int z = -32768; z <= 32767; ++z) {
    const auto zi = static_cast<std::int16_t>(z);
    const std::int16_t y = star::tanh_q15(zi);
    const double err = std::fabs(y / 32768.0 - std::tanh(z / 4096.0));
    if (err > max_err) {
      max_err = err;
      worst = z;
    }
    if (z > -32768 && star::tanh_q15(static_cast<std::int16_t>(-z)) != -y) odd = false;
    if (y < prev) monotone = false;
    prev = y;
  }
  std::printf(
      "tanh_q15: max |error| vs tanh over all 65536 Q3.12 inputs = %.4e (%.3f LSB of Q0.15) at "
      "z=%d\n",
      max_err, max_err * 32768.0, worst);
  CHECK(max_err <= star::kTanhMaxAbsError + 1e-9);
  CHECK(max_err < 1.1 / 32768.0);
  CHECK(odd);
  CHECK(monotone);
  CHECK(star::tanh_q15(32767) == 32767);
  CHECK(star::tanh_q15(-32768) == -32767);
  CHECK(star::tanh_q15(22528) == 32767);  // saturated from x = 5.5 on
  CHECK(star::tanh_q15(0) == 0);
  CHECK(star::tanh_q15(1) == 8);  // tanh'(0) = 1: 1/4096 in is 8/32768 out
  // The scalar kernels' table is the function.
  const std::int16_t* table = star::tanh_q15_table();
  bool same = true;
  for (int z = -32768; z <= 32767; ++z) {
    const auto zi = static_cast<std::int16_t>(z);
    same = same && star::tanh_q15_lookup(table, zi) == star::tanh_q15(zi);
  }
  CHECK(same);
  CHECK(star::tanh_q15_table() == table);  // built once
}

// ---------------------------------------------------------------- networks

static star::Int16Mlp random_int16(std::mt19937& rng, const std::vector<int>& dims, int wmax,
                                   int input_frac, int output_frac, int weight_frac = 14,
                                   int bias_frac = 14) {
  std::uniform_int_distribution<int> w(-wmax, wmax), b(-32768, 32767);
  std::vector<star::Int16Layer> layers;
  for (std::size_t l = 0; l + 1 < dims.size(); ++l) {
    star::Int16Layer L;
    L.in = dims[l];
    L.out = dims[l + 1];
    L.weight.resize(std::size_t(L.in) * L.out);
    for (auto& v : L.weight) v = static_cast<std::int16_t>(w(rng));
    L.bias.resize(std::size_t(L.out));
    for (auto& v : L.bias) v = static_cast<std::int16_t>(b(rng));
    L.weight_frac = weight_frac;
    L.bias_frac = bias_frac;
    layers.push_back(std::move(L));
  }
  return star::Int16Mlp(std::move(layers), input_frac, output_frac);
}

static bool same_as_reference(const star::Int16Mlp& net, const std::vector<std::int16_t>& x,
                              std::size_t n) {
  star::Workspace ws;
  std::vector<std::int16_t> ref(n * std::size_t(net.output_dim())), fast(ref.size()),
      one(ref.size());
  net.forward_q_reference(x.data(), n, ref.data());
  net.forward_q(x.data(), n, fast.data(), ws);  // batched path (block kernel if any)
  for (std::size_t r = 0; r < n; ++r) {         // single-sample path
    net.forward_q(x.data() + r * std::size_t(net.input_dim()), 1,
                  one.data() + r * std::size_t(net.output_dim()), ws);
  }
  std::size_t bad_fast = 0, bad_one = 0;
  for (std::size_t i = 0; i < ref.size(); ++i) {
    bad_fast += (fast[i] != ref[i]);
    bad_one += (one[i] != ref[i]);
  }
  if (bad_fast || bad_one) {
    std::printf("  mismatches: batched %zu, single %zu of %zu\n", bad_fast, bad_one, ref.size());
  }
  return bad_fast == 0 && bad_one == 0;
}

static void test_int16_kernels() {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> xd(-32768, 32767);
  const std::vector<std::vector<int>> shapes = {
      {14, 48, 48, 48, 48, 7},
      {13, 22, 22, 22, 22, 6},
      {1, 1},
      {3, 5, 2},
      {16, 9, 17, 1},
      {7, 33, 8},
      {300, 260, 3},  // > 2 * 127 pairs: several int32 chunks per row
  };
  for (const auto& dims : shapes) {
    for (int wmax : {32767, 2000}) {
      const star::Int16Mlp net = random_int16(rng, dims, wmax, 12, 10, 14, 14);
      // Shifts 14 (split bit 14), 17 and 19 (bit 16): the int32 parts.
      for (int l = 0; l + 1 < int(dims.size()); ++l)
        CHECK(net.block_sums(l) == star::Int16Mlp::BlockSums::int32_parts);
      const std::size_t n = 203;  // not a multiple of the block of 8
      std::vector<std::int16_t> x(n * std::size_t(dims.front()));
      for (auto& v : x) v = static_cast<std::int16_t>(xd(rng));
      CHECK(same_as_reference(net, x, n));
    }
  }
  // Worst case for the split accumulators: every product at its extreme and
  // of one sign, long rows (3000 inputs = 1500 pairs: 12 int32 chunks of 127
  // pair steps in the block kernel, several in the single-sample kernel).
  for (int sign : {1, -1}) {
    std::vector<star::Int16Layer> layers(1);
    star::Int16Layer& L = layers[0];
    L.in = 3000;
    L.out = 9;
    L.weight.assign(std::size_t(L.in) * L.out, static_cast<std::int16_t>(32767 * sign));
    L.bias.assign(std::size_t(L.out), -32768);
    L.weight_frac = 30;
    L.bias_frac = 0;  // bias shift = 30 + 30 - 0 = 60 > 40: refused
    CHECK(throws_with([&] { star::Int16Mlp bad(layers, 30, 0); }, "bias_frac"));
    // All formats Q15.0: shift 0, the sum -+3000 * 32767 * 32768 saturates.
    L.weight_frac = 0;
    const star::Int16Mlp net(layers, 0, 0);
    CHECK(net.block_sums(0) == star::Int16Mlp::BlockSums::float64);  // shift 0
    std::vector<std::int16_t> x(std::size_t(L.in) * 5, -32768);
    CHECK(same_as_reference(net, x, 5));
    star::Workspace ws;
    std::int16_t y[9 * 5];
    net.forward_q(x.data(), 5, y, ws);
    CHECK(y[0] == (sign > 0 ? -32768 : 32767));
    // Shifted down by 30 + 12 bits the exact sum fits: 3000 * 32767 * 32768 / 2^42 = 22.35.
    const star::Int16Mlp net2(layers, 30, 0);
    layers[0].weight_frac = 12;
    layers[0].bias_frac = 30;
    const star::Int16Mlp net3(layers, 30, 0);
    net3.forward_q(x.data(), 5, y, ws);
    CHECK(same_as_reference(net3, x, 5));
    const double exact = (-3000.0 * 32767.0 * 32768.0 * sign) / std::ldexp(1.0, 42) +
                         (-32768.0 / std::ldexp(1.0, 30));
    CHECK(y[0] == static_cast<std::int16_t>(std::floor(exact + 0.5)));
    (void)net2;
  }
  // The same extreme values with a shift that keeps them representable.
  {
    std::vector<star::Int16Layer> layers(1);
    star::Int16Layer& L = layers[0];
    L.in = 4001;
    L.out = 3;
    L.weight.assign(std::size_t(L.in) * L.out, -32767);
    L.bias.assign(std::size_t(L.out), 32767);
    L.weight_frac = 15;
    L.bias_frac = 0;
    const star::Int16Mlp net(layers, 15, 0);  // shift 30, bias shift 30
    CHECK(net.block_sums(0) == star::Int16Mlp::BlockSums::int32_parts);
    std::vector<std::int16_t> x(std::size_t(L.in) * 9, -32768);
    CHECK(same_as_reference(net, x, 9));
    star::Workspace ws;
    std::int16_t y[27];
    net.forward_q(x.data(), 9, y, ws);
    // (4001 * 32767 * 32768 + 32767 * 2^30) / 2^30 = 4001 * 32767 / 32768 + 32767 -> saturates
    CHECK(y[0] == 32767);
  }
  // A bias shifted by 38 bits (|bias_acc| up to 2^53) rules out the block kernel's
  // float64 sums: the int64 ones run. One layer, so no later layer hides an error;
  // outputs round(b / 4 + sum w x / 2^40), not saturated.
  for (int wmax : {32767, 300}) {
    const star::Int16Mlp net = random_int16(rng, {300, 7}, wmax, 30, 0, 10, 2);
    CHECK(net.format(0).bias_shift == 38 && net.format(0).shift == 40);
    CHECK(net.block_sums(0) == star::Int16Mlp::BlockSums::int64);
    std::vector<std::int16_t> x(300 * 77);
    for (auto& v : x) v = static_cast<std::int16_t>(xd(rng));
    CHECK(same_as_reference(net, x, 77));
  }
  // A shift of 38 with a small bias: float64 sums.
  {
    const star::Int16Mlp net = random_int16(rng, {300, 7}, 32767, 10, 2, 30, 30);
    CHECK(net.format(0).shift == 38);
    CHECK(net.block_sums(0) == star::Int16Mlp::BlockSums::float64);
    std::vector<std::int16_t> x(300 * 77);
    for (auto& v : x) v = static_cast<std::int16_t>(xd(rng));
    CHECK(same_as_reference(net, x, 77));
  }
  // The int32 parts at their limit: |w| = 32767 puts one pair in a chunk, so
  // 32766 inputs give 16383 chunks and (16383 + 1) 2^16 = 2^30 exactly; one
  // pair more takes the float64 sums. Shift 31 (15 + 16 - 0) leaves the
  // largest sums, 32766 * 32767 * 32768 / 2^31 = 16383.5, unsaturated; mixed
  // signs make lo wrap around many times and hi move both ways.
  for (int in : {32766, 32768}) {
    std::vector<star::Int16Layer> layers(1);
    star::Int16Layer& L = layers[0];
    L.in = in;
    L.out = 5;
    L.weight.resize(std::size_t(in) * 5);
    for (std::size_t i = 0; i < L.weight.size(); ++i) {  // row 0: all -32767, the others mixed
      const bool neg = i < std::size_t(in) || (i / 7) % 3 != 0;
      L.weight[i] = static_cast<std::int16_t>(neg ? -32767 : 32767);
    }
    L.bias = {0, -32767, 32767, 1, -1};
    L.weight_frac = 16;
    L.bias_frac = 0;  // bias shift 31
    const star::Int16Mlp net(layers, 15, 0);
    CHECK(net.format(0).shift == 31);
    CHECK(net.block_sums(0) == (in == 32766 ? star::Int16Mlp::BlockSums::int32_parts
                                            : star::Int16Mlp::BlockSums::float64));
    std::vector<std::int16_t> x(std::size_t(in) * 11);
    for (std::size_t i = 0; i < x.size(); ++i) {
      const std::size_t row = i / std::size_t(in);
      x[i] = row < 2 ? std::int16_t(row == 0 ? -32768 : 32767) : static_cast<std::int16_t>(xd(rng));
    }
    CHECK(same_as_reference(net, x, 11));
    star::Workspace ws;
    std::vector<std::int16_t> y(5 * 11);
    net.forward_q(x.data(), 11, y.data(), ws);
    if (in == 32766) {  // sample 0, row 0: floor(32766 * 32767 * 32768 / 2^31 + 1/2) = 16383
      CHECK(y[0] == 16383);
    }
  }
  // Negative right shift (the accumulator has fewer fractional bits than the output).
  {
    const star::Int16Mlp net =
        random_int16(rng, {5, 6, 4}, 3, 0, 14, 0, 0);  // layer 0: shift 0 + 0 - 12 < 0
    CHECK(net.format(0).shift == -12);
    std::vector<std::int16_t> x(5 * 40);
    for (auto& v : x) v = static_cast<std::int16_t>(xd(rng) / 4096);
    CHECK(same_as_reference(net, x, 40));
  }
}

// PackedWeights' uniform chunks (the avx512vnni kernel's int32-parts path):
// every pair of a group visited once, padding entries with zero weights,
// every chunk of L pairs within the bound in every row, no more chunks than
// the greedy ones, and the weights copied in the visiting order.
static void test_uniform_chunks() {
  std::mt19937 rng(5);
  int uniform = 0, greedy_only = 0;
  for (const auto& [in, out, wmax] : std::vector<std::tuple<int, int, int>>{{22, 22, 32767},
                                                                            {48, 48, 32767},
                                                                            {413, 413, 32767},
                                                                            {413, 30, 2000},
                                                                            {7, 9, 32767},
                                                                            {301, 17, 32767},
                                                                            {2, 3, 32767},
                                                                            {14, 413, 32767}}) {
    std::uniform_int_distribution<int> wd(-wmax, wmax);
    std::vector<std::int16_t> W(std::size_t(in) * std::size_t(out));
    for (auto& w : W) w = static_cast<std::int16_t>(wd(rng));
    const star::detail::PackedWeights P(W.data(), in, out);
    CHECK(P.uni_len.size() == std::size_t(P.ng) && P.uni_begin.size() == std::size_t(P.ng) + 1);
    CHECK(P.uni_w.size() == 16 * P.uni_off.size());
    for (int g = 0; g < P.ng; ++g) {
      const int L = P.uni_len[std::size_t(g)];
      const std::size_t b0 = P.uni_begin[std::size_t(g)], b1 = P.uni_begin[std::size_t(g) + 1];
      if (L == 0) {
        ++greedy_only;
        CHECK(b0 == b1);
        continue;
      }
      ++uniform;
      CHECK(L >= 1 && L <= star::detail::PackedWeights::kMaxUniform &&
            (b1 - b0) % std::size_t(L) == 0);
      const auto chunks = int((b1 - b0) / std::size_t(L));
      CHECK(chunks <= P.group_begin[std::size_t(g) + 1] - P.group_begin[std::size_t(g)]);
      CHECK(chunks == (P.np + L - 1) / L);
      std::vector<int> seen(std::size_t(P.np), 0);
      bool ok = true;
      for (int c = 0; c < chunks; ++c) {
        std::int64_t l1[8] = {};
        for (int k = 0; k < L; ++k) {
          const std::size_t e = b0 + std::size_t(c * L + k);
          const int off = P.uni_off[e];
          ok = ok && off % 64 == 0 && off / 64 < P.np;
          const std::int16_t* w = P.uni_w.data() + 16 * e;
          bool zero = true;
          for (int i = 0; i < 16; ++i) zero = zero && w[i] == 0;
          if (!zero) ++seen[std::size_t(off / 64)];
          for (int r = 0; r < 8; ++r) {
            const int o = 8 * g + r;
            for (int t = 0; t < 2; ++t) {  // the copy is the pair's weights, or zero padding
              const std::int16_t want = o < out ? P.at(o, 2 * (off / 64) + t) : std::int16_t(0);
              ok = ok && (w[2 * r + t] == want || zero);
            }
            l1[r] += std::abs(int(w[2 * r])) + std::abs(int(w[2 * r + 1]));
          }
        }
        for (const std::int64_t v : l1) ok = ok && v <= star::detail::PackedWeights::kMaxChunkL1;
      }
      for (int j = 0; j < P.np; ++j) {  // each pair once (an all-zero pair may read as padding)
        bool zero_pair = true;
        for (int r = 0; r < 8 && 8 * g + r < out; ++r)
          zero_pair = zero_pair && P.at(8 * g + r, 2 * j) == 0 &&
                      (2 * j + 1 >= in || P.at(8 * g + r, 2 * j + 1) == 0);
        ok = ok && (seen[std::size_t(j)] == 1 || (zero_pair && seen[std::size_t(j)] == 0));
      }
      CHECK(ok);
    }
  }
  CHECK(uniform > 0 && greedy_only > 0);  // both ways taken
}

static void test_int16_validation() {
  auto make = [](int in, int out, std::size_t nw, std::size_t nb, int wf, int bf) {
    std::vector<star::Int16Layer> layers(1);
    layers[0].in = in;
    layers[0].out = out;
    layers[0].weight.assign(nw, 1);
    layers[0].bias.assign(nb, 1);
    layers[0].weight_frac = wf;
    layers[0].bias_frac = bf;
    return layers;
  };
  CHECK(throws_with([&] { star::Int16Mlp n(make(3, 2, 5, 2, 10, 10), 10, 10); },
                    "weight has 5 elements"));
  CHECK(throws_with([&] { star::Int16Mlp n(make(3, 2, 6, 3, 10, 10), 10, 10); }, "bias has 3"));
  CHECK(throws_with([&] { star::Int16Mlp n(make(3, 2, 6, 2, 31, 10), 10, 10); }, "weight_frac"));
  CHECK(throws_with([&] { star::Int16Mlp n(make(3, 2, 6, 2, 10, 10), -1, 10); }, "input_frac"));
  CHECK(throws_with([&] { star::Int16Mlp n(make(0, 2, 0, 2, 10, 10), 10, 10); },
                    "in and out must be >= 1"));
  auto layers = make(3, 2, 6, 2, 10, 10);
  layers[0].weight[4] = -32768;
  CHECK(throws_with([&] { star::Int16Mlp n(layers, 10, 10); }, "-32768"));
  std::vector<star::Int16Layer> two = make(3, 2, 6, 2, 10, 10);
  two.push_back(make(3, 1, 3, 1, 10, 10)[0]);
  CHECK(throws_with([&] { star::Int16Mlp n(two, 10, 10); }, "does not match the previous layer"));
}

// The batched int16 kernel's vector tanh against tanh_q15, every input.
static void test_tanh_q15_vec() {
#if defined(STAR_HAVE_AVX2_KERNELS)
  if (!star::cpu_has_avx2()) return;
  std::vector<std::int16_t> z(65536 + 5), y(z.size());  // a tail of 5: a partial vector
  for (std::size_t i = 0; i < z.size(); ++i)
    z[i] = static_cast<std::int16_t>(int(i % 65536) - 32768);
  star::detail::avx2::tanh_q15_vec(z.data(), z.size(), y.data());
  std::size_t bad = 0;
  for (std::size_t i = 0; i < z.size(); ++i) bad += (y[i] != star::tanh_q15(z[i]));
  CHECK(bad == 0);
  std::vector<std::int16_t> w = z;  // in place, as the single-sample path calls it
  star::detail::avx2::tanh_q15_vec(w.data(), w.size(), w.data());
  CHECK(w == y);
#endif
}

// The AVX2 kernel's tanh against std::tanh in double.
static void test_tanh_ps() {
#if defined(STAR_HAVE_AVX2_KERNELS)
  if (!star::cpu_has_avx2()) return;
  std::vector<float> x;
  for (int i = -200000; i <= 200000; ++i) x.push_back(static_cast<float>(i) * 1e-4f);
  for (float v : {1e-30f, -1e-30f, 1e-8f, 0.0625f, -0.0625f, 0.06249f, 30.0f, -1e30f, 0.0f})
    x.push_back(v);
  std::vector<float> y(x.size());
  star::detail::avx2::tanh_f32(x.data(), x.size(), y.data());
  double worst = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i)
    worst = std::max(worst, std::fabs(double(y[i]) - std::tanh(double(x[i]))));
  std::printf("tanh_ps: max |error| vs tanh = %.3e over %zu inputs\n", worst, x.size());
  CHECK(worst < 1e-6);
  CHECK(y[x.size() - 1] == 0.0f);
#endif
}

static void test_fp32() {
  std::mt19937 rng(5);
  std::normal_distribution<float> nd(0.0f, 0.4f);
  const std::vector<int> dims = {14, 40, 40, 7};
  std::vector<star::Fp32Layer> layers;
  for (std::size_t l = 0; l + 1 < dims.size(); ++l) {
    star::Fp32Layer L;
    L.in = dims[l];
    L.out = dims[l + 1];
    L.weight.resize(std::size_t(L.in) * L.out);
    for (auto& v : L.weight) v = nd(rng);
    L.bias.resize(std::size_t(L.out));
    for (auto& v : L.bias) v = nd(rng);
    layers.push_back(L);
  }
  const star::Fp32Mlp net(layers);
  CHECK(net.num_params() == 14u * 40 + 40 + 40 * 40 + 40 + 40 * 7 + 7);
  CHECK(net.param_bytes() == 4 * net.num_params());
  const std::size_t n = 130;
  std::vector<float> x(n * 14), y(n * 7);
  for (auto& v : x) v = 2.0f * nd(rng);
  star::Workspace ws;
  CHECK(net.forward(x.data(), n, y.data(), ws) == star::Status::ok);
  double max_err = 0.0;
  for (std::size_t r = 0; r < n; ++r) {
    std::vector<double> cur(x.begin() + std::ptrdiff_t(r * 14),
                            x.begin() + std::ptrdiff_t(r * 14 + 14));
    for (std::size_t l = 0; l < layers.size(); ++l) {
      std::vector<double> nxt(std::size_t(layers[l].out));
      for (int o = 0; o < layers[l].out; ++o) {
        double a = layers[l].bias[std::size_t(o)];
        for (int i = 0; i < layers[l].in; ++i)
          a += double(layers[l].weight[std::size_t(o * layers[l].in + i)]) * cur[std::size_t(i)];
        nxt[std::size_t(o)] = (l + 1 < layers.size()) ? std::tanh(a) : a;
      }
      cur = nxt;
    }
    for (int o = 0; o < 7; ++o)
      max_err = std::max(max_err, std::fabs(cur[std::size_t(o)] - y[r * 7 + std::size_t(o)]));
  }
  CHECK(max_err < 1e-4);
  // The one-sample path (calls of 1 row) gives the batch path's results to rounding.
  double max_diff = 0.0;
  for (std::size_t r = 0; r < n; ++r) {
    float one[7];
    CHECK(net.forward(x.data() + r * 14, 1, one, ws) == star::Status::ok);
    for (int o = 0; o < 7; ++o)
      max_diff = std::max(max_diff, double(std::fabs(one[o] - y[r * 7 + std::size_t(o)])));
  }
  CHECK(max_diff < 1e-5);
  x[3 * 14 + 5] = std::nanf("");
  std::size_t bad = 0;
  CHECK(net.forward(x.data(), n, y.data(), ws, &bad) == star::Status::non_finite_input);
  CHECK(bad == 3);
  layers[1].weight[2] = std::numeric_limits<float>::infinity();
  CHECK(throws_with([&] { star::Fp32Mlp b(layers); }, "layer 1: weight is not finite"));
}

// ---------------------------------------------------------------- spec + emulator

static star::HardwareSpec test_spec() {
  star::HardwareSpec s;
  s.name = "test";
  s.sram_bytes = 1000;
  s.sram_access_bits = 64;
  s.sram_read_energy_pj = 10.0;
  s.sram_write_energy_pj = 12.0;
  s.spi_ns_per_transfer = 25.0;
  s.spi_bits_per_transfer = 1;
  s.spi_lanes = 1;
  s.spi_setup_ns_per_load = 100.0;
  s.spi_energy_pj_per_byte = 1000.0;
  s.supports_fp32 = true;
  s.supports_int16 = true;
  s.mac_latency_ns_fp32 = 4.0;
  s.mac_latency_ns_int16 = 1.0;
  s.parallel_macs = 8;
  s.mac_energy_pj_fp32 = 4.6;
  s.mac_energy_pj_int16 = 1.1;
  s.activation_latency_ns = 2.0;
  s.parallel_activations = 3;
  s.activation_energy_pj = 5.0;
  s.static_power_mw = 0.5;
  return s;
}

static void test_spec_validation() {
  star::HardwareSpec s = test_spec();
  s.validate();  // does not throw
  CHECK(throws_with(
      [&] {
        auto t = test_spec();
        t.sram_bytes = 0;
        t.validate();
      },
      "'sram_bytes'"));
  CHECK(throws_with(
      [&] {
        auto t = test_spec();
        t.mac_latency_ns_int16 = -1;
        t.validate();
      },
      "'mac_latency_ns_int16' must be >= 0"));
  CHECK(throws_with(
      [&] {
        auto t = test_spec();
        t.spi_ns_per_transfer = 0;
        t.validate();
      },
      "'spi_ns_per_transfer' must be > 0"));
  CHECK(throws_with(
      [&] {
        auto t = test_spec();
        t.static_power_mw = std::nan("");
        t.validate();
      },
      "'static_power_mw'"));
  CHECK(throws_with(
      [&] {
        auto t = test_spec();
        t.supports_fp32 = t.supports_int16 = false;
        t.validate();
      },
      "supports_fp32"));
  CHECK(throws_with(
      [&] {
        star::Accelerator a([] {
          auto t = test_spec();
          t.parallel_macs = 0;
          return t;
        }());
      },
      "'parallel_macs'"));
  // from_fields: the full set round-trips; unknown / missing / repeated / mistyped fields are
  // errors.
  std::vector<std::pair<std::string, double>> kv;
  for (const auto& f : star::HardwareSpec::fields()) kv.emplace_back(f.name, s.get(f.name));
  const star::HardwareSpec back = star::HardwareSpec::from_fields(kv, "rt");
  for (const auto& f : star::HardwareSpec::fields()) CHECK(back.get(f.name) == s.get(f.name));
  auto with = [&](const std::string& key, double v) {
    auto c = kv;
    for (auto& p : c)
      if (p.first == key) p.second = v;
    return c;
  };
  CHECK(throws_with(
      [&] {
        auto c = kv;
        c.emplace_back("sram_kb", 2.0);
        star::HardwareSpec::from_fields(c);
      },
      "unknown field 'sram_kb'"));
  CHECK(throws_with(
      [&] {
        auto c = kv;
        c.erase(c.begin() + 3);
        star::HardwareSpec::from_fields(c);
      },
      "'sram_write_energy_pj' is missing"));
  CHECK(throws_with(
      [&] {
        auto c = kv;
        c.push_back(c[0]);
        star::HardwareSpec::from_fields(c);
      },
      "'sram_bytes' is given twice"));
  CHECK(throws_with([&] { star::HardwareSpec::from_fields(with("spi_lanes", 2.5)); },
                    "'spi_lanes' must be a whole number"));
  CHECK(throws_with([&] { star::HardwareSpec::from_fields(with("sram_bytes", 0)); },
                    "'sram_bytes' must be a whole number >= 1"));
  CHECK(throws_with([&] { star::HardwareSpec::from_fields(with("supports_fp32", 2)); },
                    "'supports_fp32' must be true or false"));
  CHECK(throws_with([&] { star::HardwareSpec::from_fields(with("activation_latency_ns", -2)); },
                    "'activation_latency_ns' must be >= 0"));
}

static star::Int16Mlp net_with_params(std::mt19937& rng, int K) {
  return random_int16(rng, {4, K, 3}, 100, 12, 12);
}

static void test_emulator_costs() {
  const star::HardwareSpec s = test_spec();
  star::Accelerator acc(s);
  // SPI: ceil(8 B / (bits * lanes)) transfers per tile, + setup per tile.
  star::Report r = acc.load_cost(300);
  CHECK(r.loads == 1 && r.bytes_loaded == 300);
  CHECK(r.load_ns == 100.0 + 2400 * 25.0);
  CHECK(r.sram_writes == 38);  // ceil(2400 / 64)
  CHECK(r.load_pj == 300 * 1000.0 + 38 * 12.0);
  // Tiling: 2500 bytes through a 1000-byte SRAM = tiles of 1000, 1000, 500.
  r = acc.load_cost(2500);
  CHECK(r.loads == 3);
  CHECK(r.load_ns == 3 * 100.0 + (8000 + 8000 + 4000) * 25.0);
  CHECK(r.sram_writes == 125 + 125 + 63);
  {
    star::HardwareSpec q = s;
    q.spi_bits_per_transfer = 4;
    q.spi_lanes = 4;
    q.spi_setup_ns_per_load = 0;
    star::Accelerator a(q);
    CHECK(a.load_cost(3).load_ns == 2 * 25.0);  // 24 bits / 16 per transfer -> 2
    CHECK(a.load_cost(2).load_ns == 1 * 25.0);
    CHECK(a.load_cost(2001).loads == 3);
    CHECK(a.load_cost(2001).load_ns == (500 + 500 + 1) * 25.0);  // ceil per tile
  }
  // Inference: per layer ceil(in * out / parallel_macs) steps; activations only on hidden layers.
  std::mt19937 rng(1);
  const star::Int16Mlp net = random_int16(rng, {5, 7, 3}, 100, 12, 12);  // 35 + 21 MACs
  r = acc.inference_cost(net.shape(), star::Precision::int16);
  CHECK(r.macs == 56 && r.activations == 7);
  CHECK(r.compute_ns == (5 + 3) * 1.0);  // ceil(35/8) + ceil(21/8)
  CHECK(r.activation_ns == 3 * 2.0);     // ceil(7/3)
  CHECK(r.sram_reads == 17);             // ceil(66 params * 16 bits / 64)
  CHECK(std::fabs(r.compute_pj - (56 * 1.1 + 17 * 10.0)) < 1e-9);
  CHECK(std::fabs(r.activation_pj - 7 * 5.0) < 1e-12);
  const star::Report rf = acc.inference_cost(net.shape(), star::Precision::fp32);
  CHECK(rf.compute_ns == (5 + 3) * 4.0 && rf.sram_reads == 33);
}

static void test_emulator_residency() {
  star::HardwareSpec s = test_spec();
  star::Accelerator acc(s);
  std::mt19937 rng(2);
  const star::Int16Mlp a = net_with_params(rng, 20);  // (4*20+20 + 20*3+3) = 163 params = 326 B
  const star::Int16Mlp b = net_with_params(rng, 20);
  const star::Int16Mlp big = net_with_params(rng, 200);  // 1603 params = 3206 B > 1000
  CHECK(a.param_bytes() == 326);
  CHECK(big.param_bytes() == 3206);
  CHECK(acc.fits(a) && !acc.fits(big));
  CHECK(a.id() != b.id());
  star::Workspace ws;
  std::vector<float> x(4 * 10, 0.1f), y(3 * 10);
  star::Report r;
  // First inference loads a; the second finds it resident.
  CHECK(acc.infer(a, x.data(), 1, y.data(), ws, &r) == star::Status::ok);
  CHECK(r.loads == 1 && r.bytes_loaded == 326 && r.inferences == 1);
  CHECK(acc.is_resident(a) && !acc.is_resident(b));
  CHECK(acc.infer(a, x.data(), 1, y.data(), ws, &r) == star::Status::ok);
  CHECK(r.loads == 0 && r.bytes_loaded == 0 && r.load_ns == 0.0 && r.load_pj == 0.0);
  CHECK(acc.load(a, &r) == star::Status::ok);
  CHECK(r.loads == 0);
  // Another network evicts it; loading a again pays again.
  CHECK(acc.load(b, &r) == star::Status::ok && r.loads == 1);
  CHECK(acc.is_resident(b) && !acc.is_resident(a));
  CHECK(acc.infer(a, x.data(), 10, y.data(), ws, &r) == star::Status::ok);
  CHECK(r.loads == 1 && r.inferences == 10 && r.macs == 10 * a.shape().macs());
  // A copy keeps its identity (same weights, same network).
  const star::Int16Mlp a2 = a;
  CHECK(acc.is_resident(a2));
  // The big network streams on every inference, in 4 tiles, and stays non-resident.
  CHECK(acc.load(big, &r) == star::Status::ok && r.loads == 0);  // cannot be made resident
  CHECK(acc.infer(big, x.data(), 3, y.data(), ws, &r) == star::Status::ok);
  CHECK(r.loads == 3 * 4 && r.bytes_loaded == 3 * 3206);
  CHECK(acc.resident_id() == star::kNoNetwork);
  const star::Report one = acc.load_cost(3206);
  CHECK(std::fabs(r.load_ns - 3 * one.load_ns) < 1e-6);
  // Static energy = power * time.
  CHECK(std::fabs(r.static_pj - 0.5 * r.total_ns()) < 1e-6 * r.static_pj);
  // After streaming, the small network must be loaded again.
  CHECK(acc.infer(a, x.data(), 1, y.data(), ws, &r) == star::Status::ok && r.loads == 1);
  // Counters hold the sum of all reports and reset to zero.
  const star::Report c = acc.counters();
  CHECK(c.inferences == 1 + 1 + 10 + 3 + 1);
  CHECK(c.loads == 1 + 0 + 0 + 1 + 1 + 0 + 12 + 1);
  acc.reset_counters();
  CHECK(acc.counters().inferences == 0 && acc.counters().total_pj() == 0.0);
  CHECK(acc.is_resident(a));  // resetting counters keeps residency
  acc.evict();
  CHECK(!acc.is_resident(a));
  // A spec without fp32 refuses an fp32 network.
  s.supports_fp32 = false;
  star::Accelerator int_only(s);
  std::vector<star::Fp32Layer> fl(1);
  fl[0].in = 4;
  fl[0].out = 3;
  fl[0].weight.assign(12, 0.5f);
  fl[0].bias.assign(3, 0.0f);
  const star::Fp32Mlp f(fl);
  CHECK(int_only.infer(f, x.data(), 1, y.data(), ws, &r) == star::Status::precision_not_supported);
  CHECK(int_only.load(f) == star::Status::precision_not_supported);
  CHECK(int_only.counters().inferences == 0);
  // Non-finite input: an error, and nothing is counted.
  x[2] = std::nanf("");
  std::size_t bad = 99;
  CHECK(acc.infer(a, x.data(), 2, y.data(), ws, &r, &bad) == star::Status::non_finite_input);
  CHECK(bad == 0);
  CHECK(acc.counters().inferences == 0);
}

// Every kernel's vector tanh against tanh_q15 (int16, every input) and std::tanh (fp32).
static void test_vector_tanh_all() {
#if defined(STAR_HAVE_X86_KERNELS)
  std::vector<std::int16_t> z(65536 + 5), want(z.size()), y(z.size());
  for (std::size_t i = 0; i < z.size(); ++i) {
    z[i] = static_cast<std::int16_t>(int(i % 65536) - 32768);
    want[i] = star::tanh_q15(z[i]);
  }
  using Fn = void (*)(const std::int16_t*, std::size_t, std::int16_t*) noexcept;
  const std::pair<star::Kernel, Fn> fns[] = {
      {star::Kernel::avxvnni, &star::detail::avxvnni::tanh_q15_vec},
      {star::Kernel::avx512vnni, &star::detail::vnni256::tanh_q15_vec},
      {star::Kernel::avx512, &star::detail::avx512::tanh_q15_vec},
      {star::Kernel::avx512vnni, &star::detail::avx512vnni::tanh_q15_vec}};
  for (const auto& [k, fn] : fns) {
    if (!star::kernel_supported(k)) continue;
    for (std::size_t n : {z.size(), std::size_t(31), std::size_t(0)}) {
      std::fill(y.begin(), y.end(), std::int16_t(7));
      fn(z.data(), n, y.data());
      CHECK(std::equal(y.begin(), y.begin() + std::ptrdiff_t(n), want.begin()));
      CHECK(n == z.size() || y[n] == 7);  // nothing written past n
    }
  }
  if (star::kernel_supported(star::Kernel::avx512)) {
    std::vector<float> x;
    for (int i = -200000; i <= 200000; ++i) x.push_back(static_cast<float>(i) * 1e-4f);
    for (float v : {1e-30f, -1e-30f, 1e-8f, 0.0625f, -0.0625f, 30.0f, -1e30f, 0.0f}) x.push_back(v);
    std::vector<float> t(x.size());
    star::detail::avx512::tanh_f32(x.data(), x.size(), t.data());
    double worst = 0.0;
    for (std::size_t i = 0; i < x.size(); ++i)
      worst = std::max(worst, std::fabs(double(t[i]) - std::tanh(double(x[i]))));
    std::printf("tanh_ps (avx512): max |error| vs tanh = %.3e\n", worst);
    CHECK(worst < 1e-6);
    CHECK(t[x.size() - 1] == 0.0f);
  }
#endif
}

// The NEON kernel's vector tanh against tanh_q15, every input (AArch64).
static void test_neon_tanh() {
#if defined(STAR_HAVE_NEON_KERNELS)
  std::vector<std::int16_t> z(65536 + 5), y(z.size());
  for (std::size_t i = 0; i < z.size(); ++i)
    z[i] = static_cast<std::int16_t>(int(i % 65536) - 32768);
  star::detail::neon::tanh_q15_vec(z.data(), z.size(), y.data());
  std::size_t bad = 0;
  for (std::size_t i = 0; i < z.size(); ++i) bad += (y[i] != star::tanh_q15(z[i]));
  CHECK(bad == 0);
#endif
}

// The kernel dispatch: names, the supported set, set_kernel.
static void test_dispatch() {
  star::Kernel k = star::Kernel::avx2;
  CHECK(star::parse_kernel("scalar", &k) && k == star::Kernel::scalar);
  CHECK(star::parse_kernel("avx512vnni", &k) && k == star::Kernel::avx512vnni);
  CHECK(!star::parse_kernel("sse9", &k));
  CHECK(star::kernel_supported(star::Kernel::scalar));
  CHECK(star::kernel_supported(star::best_kernel()));
  CHECK(star::kernel_env_error().empty() || std::getenv("STAR_KERNEL") != nullptr);
  const star::Kernel was = star::active_kernel();
  for (int i = 0; i < star::kNumKernels; ++i) {
    const auto ki = static_cast<star::Kernel>(i);
    CHECK(star::set_kernel(ki) == star::kernel_supported(ki));
    if (star::kernel_supported(ki)) CHECK(star::active_kernel() == ki);
  }
  star::set_kernel(was);
}

int main() {
  std::printf("star_core_tests: kernel = %s (this CPU runs %s)\n", star::simd_kernel_name(),
              star::kernel_list(true).c_str());
  test_rounding();
  test_saturation();
  test_tanh_unit();
  test_int16_validation();
  test_uniform_chunks();
  test_tanh_q15_vec();
  test_tanh_ps();
  test_vector_tanh_all();
  test_neon_tanh();
  test_dispatch();
  // Every kernel this CPU runs (scalar: the portable code other CPUs run).
  const star::Kernel was = star::active_kernel();
  for (int i = 0; i < star::kNumKernels; ++i) {
    const auto k = static_cast<star::Kernel>(i);
    if (!star::set_kernel(k)) continue;
    std::printf("star_core_tests: kernel = %s\n", star::simd_kernel_name());
    test_quantize_input();
    test_int16_kernels();
    test_fp32();
  }
  star::set_kernel(was);
  test_spec_validation();
  test_emulator_costs();
  test_emulator_residency();
  return star_test::check_summary("star_core_tests");
}
