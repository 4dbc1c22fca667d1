// A plain C++ program using STAR's core with no Python: build a random actor
// (paper IV-A shape: 4 hidden tanh layers of K units), quantise it to int16
// by hand, run it on the emulated accelerator and print the report.
//
//   cmake -S . -B build/cpp -DPython_EXECUTABLE=$(which python) && cmake --build build/cpp -j2
//   ./build/cpp/star_accelerator_example [K]
#include <cstdio>
#include <cstdlib>
#include <random>
#include <star/star.hpp>
#include <vector>

namespace {

// The paper's reading of the accelerator (models/hardware/star-paper.json,
// where each value's source is given), built in code.
star::HardwareSpec paper_spec() {
  star::HardwareSpec s;
  s.name = "star-paper (in code)";
  s.sram_bytes = 32768;
  s.sram_access_bits = 64;
  s.sram_read_energy_pj = 20.0;
  s.sram_write_energy_pj = 20.0;
  s.spi_ns_per_transfer = 25.0;
  s.spi_bits_per_transfer = 1;
  s.spi_lanes = 1;
  s.spi_setup_ns_per_load = 0.0;
  s.spi_energy_pj_per_byte = 6600.0;
  s.supports_fp32 = true;
  s.supports_int16 = true;
  s.mac_latency_ns_fp32 = 1.0;
  s.mac_latency_ns_int16 = 1.0;
  s.parallel_macs = 1;
  s.mac_energy_pj_fp32 = 4.6;
  s.mac_energy_pj_int16 = 1.1;
  s.activation_latency_ns = 2.0;
  s.parallel_activations = 1;
  s.activation_energy_pj = 11.1;
  s.static_power_mw = 0.0;
  s.validate();
  return s;
}

void print_report(const char* what, const star::Report& r) {
  std::printf("%s\n", what);
  std::printf(
      "  inferences %llu, loads %llu, bytes loaded %llu, MACs %llu, activations %llu,\n"
      "  SRAM reads %llu, SRAM writes %llu\n",
      (unsigned long long)r.inferences, (unsigned long long)r.loads,
      (unsigned long long)r.bytes_loaded, (unsigned long long)r.macs,
      (unsigned long long)r.activations, (unsigned long long)r.sram_reads,
      (unsigned long long)r.sram_writes);
  std::printf("  time   load %.1f ns, compute %.1f ns, activation %.1f ns, total %.1f ns\n",
              r.load_ns, r.compute_ns, r.activation_ns, r.total_ns());
  std::printf(
      "  energy load %.1f pJ, compute %.1f pJ, activation %.1f pJ, static %.1f pJ, total %.1f pJ\n",
      r.load_pj, r.compute_pj, r.activation_pj, r.static_pj, r.total_pj());
}

}  // namespace

int main(int argc, char** argv) {
  const int dof = 7;
  const int K = argc > 1 ? std::atoi(argv[1]) : 48;
  if (K < 1) {
    std::fprintf(stderr, "usage: %s [K >= 1]\n", argv[0]);
    return 2;
  }
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> w(-20000, 20000);
  const int dims[] = {dof + 7, K, K, K, K, dof};
  std::vector<star::Int16Layer> layers;
  for (int l = 0; l < 5; ++l) {
    star::Int16Layer L;
    L.in = dims[l];
    L.out = dims[l + 1];
    L.weight.resize(std::size_t(L.in) * L.out);
    for (auto& v : L.weight) v = static_cast<std::int16_t>(w(rng) / 8);
    L.bias.resize(std::size_t(L.out));
    for (auto& v : L.bias) v = static_cast<std::int16_t>(w(rng));
    L.weight_frac = 15;  // weights in Q0.15: |w| < 0.08 here
    L.bias_frac = 15;
    layers.push_back(std::move(L));
  }
  // Input Q3.12 (|x| < 8), output Q3.12.
  star::Int16Mlp net(std::move(layers), 12, 12, "example");
  std::printf(
      "network: %d -> 4 x [%d] -> %d, %llu params, %llu bytes at int16, %llu MACs per inference\n",
      dof + 7, K, dof, (unsigned long long)net.num_params(), (unsigned long long)net.param_bytes(),
      (unsigned long long)net.shape().macs());

  star::Accelerator acc(paper_spec());
  star::Workspace ws;
  std::vector<float> x(static_cast<std::size_t>(dof + 7), 0.25f);
  std::vector<float> y(static_cast<std::size_t>(dof));
  star::Report r;
  if (acc.infer(net, x.data(), 1, y.data(), ws, &r) != star::Status::ok) return 1;
  print_report("first inference (loads the network):", r);
  if (acc.infer(net, x.data(), 1, y.data(), ws, &r) != star::Status::ok) return 1;
  print_report("second inference (network resident):", r);
  std::printf("output:");
  for (float v : y) std::printf(" %.4f", v);
  std::printf("\n");
  print_report("counters for the task:", acc.counters());
  return 0;
}
