// Emulator of the memory-starved NN accelerator of paper IV-A: on-chip SRAM,
// weights loaded over SPI, MAC and activation timing, and an energy account.
//
// Residency. The SRAM holds at most one network, identified by the network's
// id(). load(net) pays SPI time and energy only when net is not already
// resident. A network larger than the SRAM can never be resident: every
// inference streams it through the SRAM in tiles of sram_bytes (the
// memory-rich baseline's situation, paper IV-B) and leaves no network
// resident. infer() loads implicitly, so a caller may skip load().
//
// Cost model, per call (all of it in the returned Report):
//   load of B bytes:  tiles = ceil(B / sram_bytes); for each tile of b bytes
//                     spi_setup_ns_per_load + ceil(8 b / (spi_bits_per_transfer
//                     * spi_lanes)) * spi_ns_per_transfer;
//                     energy B * spi_energy_pj_per_byte + SRAM writes *
//                     sram_write_energy_pj, SRAM writes = ceil(8 b / sram_access_bits)
//                     per tile. `loads` counts tiles (bursts).
//   one inference:    compute = sum over layers ceil(in * out / parallel_macs)
//                     * mac_latency_ns_<precision>; MAC energy = MACs *
//                     mac_energy_pj_<precision>; every weight and bias is read
//                     from SRAM once: ceil(8 param_bytes / sram_access_bits)
//                     reads * sram_read_energy_pj, counted with compute.
//                     activation = sum over hidden layers ceil(out /
//                     parallel_activations) * activation_latency_ns; energy
//                     activations * activation_energy_pj.
//   static:           static_power_mw * (load + compute + activation) ns.
// Load, compute and activation are serial (no overlap), as in the paper's
// sum of loading time and inference latency. Activations between layers are
// held in the datapath's registers, not in the weight SRAM.
//
// Counters accumulate every call's report until reset_counters().
#pragma once

#include <cstdint>
#include <string>

#include "star/hardware_spec.hpp"
#include "star/mlp.hpp"

namespace star {

struct Report {
  std::uint64_t inferences = 0;
  std::uint64_t loads = 0;         // SPI bursts (tiles)
  std::uint64_t bytes_loaded = 0;  // over SPI
  std::uint64_t macs = 0;
  std::uint64_t activations = 0;
  std::uint64_t sram_reads = 0;   // accesses of sram_access_bits
  std::uint64_t sram_writes = 0;  // accesses of sram_access_bits
  double load_ns = 0.0;
  double compute_ns = 0.0;
  double activation_ns = 0.0;
  double load_pj = 0.0;        // SPI + SRAM writes
  double compute_pj = 0.0;     // MACs + SRAM reads
  double activation_pj = 0.0;  // tanh
  double static_pj = 0.0;      // static power over the reported time

  double total_ns() const noexcept { return load_ns + compute_ns + activation_ns; }
  double total_pj() const noexcept { return load_pj + compute_pj + activation_pj + static_pj; }

  Report& operator+=(const Report& o) noexcept {
    inferences += o.inferences;
    loads += o.loads;
    bytes_loaded += o.bytes_loaded;
    macs += o.macs;
    activations += o.activations;
    sram_reads += o.sram_reads;
    sram_writes += o.sram_writes;
    load_ns += o.load_ns;
    compute_ns += o.compute_ns;
    activation_ns += o.activation_ns;
    load_pj += o.load_pj;
    compute_pj += o.compute_pj;
    activation_pj += o.activation_pj;
    static_pj += o.static_pj;
    return *this;
  }
  // Whether r * n and (*this + r) keep every count below 2^64 (checked before the
  // unchecked arithmetic below, so a counter never wraps around).
  bool counts_fit(std::uint64_t n, const Report& base) const noexcept {
    const std::uint64_t mine[] = {inferences,  loads,      bytes_loaded, macs,
                                  activations, sram_reads, sram_writes};
    const std::uint64_t theirs[] = {base.inferences,  base.loads,      base.bytes_loaded, base.macs,
                                    base.activations, base.sram_reads, base.sram_writes};
    for (int k = 0; k < 7; ++k) {
      std::uint64_t prod = 0, sum = 0;
      if (__builtin_mul_overflow(mine[k], n, &prod) ||
          __builtin_add_overflow(prod, theirs[k], &sum))
        return false;
    }
    return true;
  }
  // r * n: n repetitions of r.
  Report times(std::uint64_t n) const noexcept {
    Report r = *this;
    const double d = static_cast<double>(n);
    r.inferences *= n;
    r.loads *= n;
    r.bytes_loaded *= n;
    r.macs *= n;
    r.activations *= n;
    r.sram_reads *= n;
    r.sram_writes *= n;
    r.load_ns *= d;
    r.compute_ns *= d;
    r.activation_ns *= d;
    r.load_pj *= d;
    r.compute_pj *= d;
    r.activation_pj *= d;
    r.static_pj *= d;
    return r;
  }
};

inline constexpr std::uint64_t kNoNetwork = 0;  // resident_id() when SRAM holds none
// Largest load load_cost() accounts (1 EiB): its bit counts stay below 2^64.
inline constexpr std::uint64_t kMaxLoadBytes = std::uint64_t(1) << 60;

inline std::uint64_t ceil_div(std::uint64_t a, std::uint64_t b) noexcept {
  return a / b + (a % b != 0 ? 1 : 0);
}

class Accelerator {
 public:
  explicit Accelerator(HardwareSpec spec) : spec_(std::move(spec)) { spec_.validate(); }

  const HardwareSpec& spec() const noexcept { return spec_; }

  bool supports(Precision p) const noexcept {
    return p == Precision::fp32 ? spec_.supports_fp32 : spec_.supports_int16;
  }
  bool fits(std::uint64_t param_bytes) const noexcept { return param_bytes <= spec_.sram_bytes; }
  template <class Net>
  bool fits(const Net& net) const noexcept {
    return fits(net.param_bytes());
  }

  std::uint64_t resident_id() const noexcept { return resident_; }
  template <class Net>
  bool is_resident(const Net& net) const noexcept {
    return resident_ != kNoNetwork && resident_ == net.id();
  }

  // ---- pure cost model (no state) ----------------------------------------

  // Moving `bytes` over SPI into the SRAM, in tiles of at most sram_bytes.
  Report load_cost(std::uint64_t bytes) const noexcept {
    Report r;
    const std::uint64_t bits_per_transfer = spec_.spi_bits_per_transfer * spec_.spi_lanes;
    // Full tiles of sram_bytes, then the rest: closed form, so the cost of any size is
    // O(1) (a loop over tiles would run 2^64 times for a 1-byte SRAM and a huge load).
    // 8 * b cannot overflow: b <= sram_bytes <= 2^53 (HardwareSpec::set).
    const std::uint64_t full = bytes / spec_.sram_bytes, rest = bytes % spec_.sram_bytes;
    const auto tile_ns = [&](std::uint64_t b) {
      return spec_.spi_setup_ns_per_load +
             static_cast<double>(ceil_div(8 * b, bits_per_transfer)) * spec_.spi_ns_per_transfer;
    };
    r.loads = full + (rest > 0 ? 1 : 0);
    r.load_ns =
        static_cast<double>(full) * tile_ns(spec_.sram_bytes) + (rest > 0 ? tile_ns(rest) : 0.0);
    // bytes <= kMaxLoadBytes keeps 8 * bytes, and so every count here, below 2^64
    r.sram_writes = full * ceil_div(8 * spec_.sram_bytes, spec_.sram_access_bits) +
                    (rest > 0 ? ceil_div(8 * rest, spec_.sram_access_bits) : 0);
    r.bytes_loaded = bytes;
    r.load_pj = static_cast<double>(bytes) * spec_.spi_energy_pj_per_byte +
                static_cast<double>(r.sram_writes) * spec_.sram_write_energy_pj;
    return r;
  }

  // One inference of a network of this shape, weights already in SRAM.
  Report inference_cost(const MlpShape& shape, Precision p) const noexcept {
    Report r;
    const double mac_ns =
        p == Precision::fp32 ? spec_.mac_latency_ns_fp32 : spec_.mac_latency_ns_int16;
    const double mac_pj =
        p == Precision::fp32 ? spec_.mac_energy_pj_fp32 : spec_.mac_energy_pj_int16;
    for (const LayerShape& s : shape.layers()) {
      const std::uint64_t m = std::uint64_t(s.in) * std::uint64_t(s.out);
      r.compute_ns += static_cast<double>(ceil_div(m, spec_.parallel_macs)) * mac_ns;
      if (s.tanh) {
        r.activation_ns +=
            static_cast<double>(ceil_div(std::uint64_t(s.out), spec_.parallel_activations)) *
            spec_.activation_latency_ns;
      }
    }
    r.inferences = 1;
    r.macs = shape.macs();
    r.activations = shape.activations();
    r.sram_reads = ceil_div(8 * shape.num_params() * std::uint64_t(bytes_per_param(p)),
                            spec_.sram_access_bits);
    r.compute_pj = static_cast<double>(r.macs) * mac_pj +
                   static_cast<double>(r.sram_reads) * spec_.sram_read_energy_pj;
    r.activation_pj = static_cast<double>(r.activations) * spec_.activation_energy_pj;
    return r;
  }

  void add_static(Report& r) const noexcept { r.static_pj = spec_.static_power_mw * r.total_ns(); }

  // ---- stateful -----------------------------------------------------------

  // Make `net` resident. Costs nothing if it already is; a network larger
  // than the SRAM is left to be streamed by infer() (returns ok, costs
  // nothing, changes nothing).
  template <class Net>
  Status load(const Net& net, Report* out = nullptr) {
    Report r;
    if (!supports(net.precision())) return Status::precision_not_supported;
    if (fits(net) && !is_resident(net)) {
      r = load_cost(net.param_bytes());
      add_static(r);
      resident_ = net.id();
    }
    counters_ += r;
    if (out) *out = r;
    return Status::ok;
  }

  // Account for n inferences of `net` (loading it first if needed) without
  // computing anything. infer() = forward + this; bindings that compute with
  // the GIL released call the two separately.
  template <class Net>
  Status account(const Net& net, std::uint64_t n, Report* out = nullptr) {
    if (!supports(net.precision())) return Status::precision_not_supported;
    Report r;
    if (n > 0) {
      const Report per = inference_cost(net.shape(), net.precision());
      if (fits(net)) {
        const Report first = is_resident(net) ? Report{} : load_cost(net.param_bytes());
        Report total = counters_;
        total += first;
        if (!per.counts_fit(n, total)) return Status::count_overflow;
        r = first;
        if (!is_resident(net)) resident_ = net.id();
        r += per.times(n);
      } else {
        // Streamed through the SRAM on every inference; nothing stays resident.
        Report one = load_cost(net.param_bytes());
        one += per;
        if (!one.counts_fit(n, counters_)) return Status::count_overflow;
        r = one.times(n);
        resident_ = kNoNetwork;
      }
      add_static(r);
    }
    counters_ += r;
    if (out) *out = r;
    return Status::ok;
  }

  // n rows of input_dim floats -> n rows of output_dim floats, and the cost.
  template <class Net>
  Status infer(const Net& net, const float* x, std::size_t n, float* y, Workspace& ws,
               Report* out = nullptr, std::size_t* bad_row = nullptr) {
    if (!supports(net.precision())) return Status::precision_not_supported;
    const Status st = net.forward(x, n, y, ws, bad_row);
    if (st != Status::ok) return st;
    return account(net, n, out);
  }

  const Report& counters() const noexcept { return counters_; }
  void reset_counters() noexcept { counters_ = Report{}; }
  void evict() noexcept { resident_ = kNoNetwork; }

 private:
  HardwareSpec spec_;
  std::uint64_t resident_ = kNoNetwork;
  Report counters_;
};

}  // namespace star
