// Batched int16 against fp32 in the C++ core, for the headers on the include
// path: the paper's actor shape 14 -> 4 x K -> 7 with random weights, each
// layer quantised the way star.hardware.quantize picks its formats (largest
// fractional bits that fit the layer's largest |w| and |b|). Prints, per K,
// the best of many short runs of each network (robust on a shared machine),
// their ratio and whether the int16 outputs equal the plain reference loops
// (forward_q_reference) on 512 rows. Built and run by int16_bounds.sh.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "star/mlp.hpp"

namespace {

// Largest fractional bits f <= 30 with round(m 2^f) <= 32767.
int frac_for(double m) {
  int f = 30;
  while (f > 0 && std::floor(m * std::ldexp(1.0, f) + 0.5) > 32767) --f;
  return f;
}

struct Nets {
  star::Int16Mlp q;
  star::Fp32Mlp f;
};

Nets make_nets(int K, std::mt19937& rng) {
  const std::vector<int> dims = {14, K, K, K, K, 7};
  std::vector<star::Int16Layer> ql;
  std::vector<star::Fp32Layer> fl;
  for (std::size_t l = 0; l + 1 < dims.size(); ++l) {
    const int in = dims[l], out = dims[l + 1];
    std::normal_distribution<double> nw(0, 1.0 / std::sqrt(in)), nb(0, 0.1);
    std::vector<double> w(std::size_t(in) * std::size_t(out));
    std::vector<double> b(static_cast<std::size_t>(out));
    double mw = 0, mb = 0;
    for (auto& v : w) mw = std::max(mw, std::abs(v = nw(rng)));
    for (auto& v : b) mb = std::max(mb, std::abs(v = nb(rng)));
    star::Int16Layer L;
    L.in = in;
    L.out = out;
    L.weight_frac = frac_for(mw);
    const int acc = (l == 0 ? 13 : 15) + L.weight_frac;  // input Q2.13, hidden Q0.15
    L.bias_frac = std::max(acc - 40, std::min(acc, frac_for(mb)));
    for (double v : w)
      L.weight.push_back(std::int16_t(std::floor(v * std::ldexp(1.0, L.weight_frac) + 0.5)));
    for (double v : b)
      L.bias.push_back(std::int16_t(std::floor(v * std::ldexp(1.0, L.bias_frac) + 0.5)));
    ql.push_back(L);
    star::Fp32Layer F;
    F.in = in;
    F.out = out;
    F.weight.assign(w.begin(), w.end());
    F.bias.assign(b.begin(), b.end());
    fl.push_back(F);
  }
  return {star::Int16Mlp(ql, 13, 12), star::Fp32Mlp(fl)};
}

}  // namespace

int main(int argc, char** argv) {
  const int repeats = argc > 1 ? std::atoi(argv[1]) : 300;
  std::mt19937 rng(1);
  star::Workspace ws;
  for (int K : {22, 48, 69, 413}) {
    Nets nets = make_nets(K, rng);
    const std::size_t n = K < 100 ? 2048 : 64;  // about a millisecond per run
    std::vector<float> x(std::max<std::size_t>(n, 512) * 14), y(n * 7);
    std::uniform_real_distribution<float> u(-2, 2);
    for (auto& v : x) v = u(rng);
    std::vector<std::int16_t> xq(x.size()), yq(std::max<std::size_t>(n, 512) * 7), yr(512 * 7);
    nets.q.quantize_inputs(x.data(), x.size() / 14, xq.data());
    nets.q.forward_q(xq.data(), 512, yq.data(), ws);
    nets.q.forward_q_reference(xq.data(), 512, yr.data());
    const bool exact = std::equal(yr.begin(), yr.end(), yq.begin());
    double best_q = 0, best_f = 0;  // rows per second
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      nets.q.forward_q(xq.data(), n, yq.data(), ws);
      const auto t1 = std::chrono::steady_clock::now();
      nets.f.forward(x.data(), n, y.data(), ws);
      const auto t2 = std::chrono::steady_clock::now();
      best_q = std::max(best_q, n / std::chrono::duration<double>(t1 - t0).count());
      best_f = std::max(best_f, n / std::chrono::duration<double>(t2 - t1).count());
    }
    const double macs = double(nets.f.shape().macs());
    std::printf("K=%3d  int16 %6.1f GMAC/s  fp32 %6.1f GMAC/s  int16/fp32 %.2f  exact %s\n", K,
                best_q * macs / 1e9, best_f * macs / 1e9, best_q / best_f, exact ? "yes" : "no");
  }
}
