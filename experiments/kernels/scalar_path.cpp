// The portable scalar path (STAR_NO_SIMD, as on CPUs without the x86 kernels,
// ARM among them): tanh_q15 per value and a K = 48 int16 actor's forward_q,
// one row at a time and batched (docs/fixed_point.md, "The tanh unit"):
//   g++ -std=c++17 -O3 -DNDEBUG -DSTAR_NO_SIMD -I cpp/include -I EIGEN_DIR
//     experiments/kernels/scalar_path.cpp -o scalar_path && ./scalar_path
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "star/mlp.hpp"
int main() {
  std::vector<std::int16_t> z(1 << 16), y(z.size());
  for (std::size_t i = 0; i < z.size(); ++i) z[i] = std::int16_t((i * 40503u) & 0xFFFF);
  double best = 1e9, best_table = 1e9;
  const std::int16_t* table = star::tanh_q15_table();
  for (int r = 0; r < 50; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    for (std::size_t i = 0; i < z.size(); ++i) y[i] = star::tanh_q15(z[i]);
    auto t1 = std::chrono::steady_clock::now();
    for (std::size_t i = 0; i < z.size(); ++i) y[i] = star::tanh_q15_lookup(table, z[i]);
    auto t2 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double, std::nano>(t1 - t0).count() / z.size());
    best_table =
        std::min(best_table, std::chrono::duration<double, std::nano>(t2 - t1).count() / z.size());
    asm volatile("" ::"r"(y.data()) : "memory");
  }
  std::printf("scalar tanh_q15: %.2f ns per value computed, %.2f looked up\n", best, best_table);
  // a K = 48 int16 actor, forward_q one row at a time and batched, scalar kernels
  std::mt19937 rng(1);
  std::uniform_int_distribution<int> wd(-3000, 3000), xd(-20000, 20000);
  std::vector<int> dims = {14, 48, 48, 48, 48, 7};
  std::vector<star::Int16Layer> L;
  for (std::size_t l = 0; l + 1 < dims.size(); ++l) {
    star::Int16Layer a;
    a.in = dims[l];
    a.out = dims[l + 1];
    a.weight_frac = 14;
    a.bias_frac = 14;
    a.weight.resize(std::size_t(a.in * a.out));
    for (auto& w : a.weight) w = std::int16_t(wd(rng));
    a.bias.resize(std::size_t(a.out));
    for (auto& b : a.bias) b = std::int16_t(wd(rng));
    L.push_back(a);
  }
  star::Int16Mlp net(L, 12, 10);
  std::vector<std::int16_t> x(1024 * 14), out(1024 * 7);
  for (auto& v : x) v = std::int16_t(xd(rng));
  star::Workspace ws;
  double b1 = 1e9, bb = 1e9;
  for (int r = 0; r < 30; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < 1024; ++i) net.forward_q(x.data() + 14 * i, 1, out.data() + 7 * i, ws);
    auto t1 = std::chrono::steady_clock::now();
    net.forward_q(x.data(), 1024, out.data(), ws);
    auto t2 = std::chrono::steady_clock::now();
    b1 = std::min(b1, std::chrono::duration<double, std::nano>(t1 - t0).count() / 1024);
    bb = std::min(bb, std::chrono::duration<double, std::nano>(t2 - t1).count() / 1024);
  }
  std::printf("scalar K=48 forward_q: one row %.0f ns, batched %.0f ns per row\n", b1, bb);
}
