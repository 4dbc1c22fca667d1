// The int16 networks' outputs on fixed random networks and inputs, as one hash per
// network and kernel: cpp/run_aarch64_tests.sh runs this on x86-64 and, cross-compiled,
// under qemu-aarch64, and compares the lines (every kernel of either machine must give
// the x86-64 scalar kernel's hash). The generator is std::mt19937's raw output, the same
// on every platform.
#include <cstdint>
#include <cstdio>
#include <random>
#include <vector>

#include "star/star.hpp"

namespace {

std::uint64_t fnv(const std::vector<std::int16_t>& v) {
  std::uint64_t h = 1469598103934665603ull;
  for (std::int16_t x : v) {
    h ^= static_cast<std::uint16_t>(x);
    h *= 1099511628211ull;
  }
  return h;
}

std::int16_t draw(std::mt19937& rng, int lo, int hi) {  // in [lo, hi]
  return static_cast<std::int16_t>(lo + static_cast<int>(rng() % std::uint32_t(hi - lo + 1)));
}

}  // namespace

int main() {
  const std::vector<std::vector<int>> shapes = {
      {14, 22, 22, 22, 22, 7}, {14, 48, 48, 48, 48, 7}, {13, 69, 69, 7}, {3, 5, 2}, {20, 300, 7}};
  std::mt19937 rng(2024);
  int id = 0;
  for (const auto& dims : shapes) {
    for (int wmax : {32767, 3000}) {
      std::vector<star::Int16Layer> layers;
      for (std::size_t l = 0; l + 1 < dims.size(); ++l) {
        star::Int16Layer L;
        L.in = dims[l];
        L.out = dims[l + 1];
        for (int i = 0; i < L.in * L.out; ++i) L.weight.push_back(draw(rng, -wmax, wmax));
        for (int i = 0; i < L.out; ++i) L.bias.push_back(draw(rng, -32768, 32767));
        L.weight_frac = 14;
        L.bias_frac = 12;
        layers.push_back(L);
      }
      const star::Int16Mlp net(layers, 12, 10);
      const std::size_t n = 301;
      std::vector<std::int16_t> x(n * std::size_t(dims.front())), y(n * std::size_t(dims.back()));
      for (auto& v : x) v = draw(rng, -32768, 32767);
      for (int k = 0; k < star::kNumKernels; ++k) {
        if (!star::set_kernel(static_cast<star::Kernel>(k))) continue;
        star::Workspace ws;
        net.forward_q(x.data(), n, y.data(), ws);
        std::printf("net %d %s %016llx\n", id, star::kernel_name(static_cast<star::Kernel>(k)),
                    static_cast<unsigned long long>(fnv(y)));
      }
      ++id;
    }
  }
  return 0;
}
