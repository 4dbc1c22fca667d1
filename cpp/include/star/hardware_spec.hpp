// The emulated accelerator's parameters (paper IV-A; see
// ../shared/reference/hardware.md and models/hardware/*.json).
//
// Every number the emulator uses is a named field here; the spec files give
// each field's value and its source. Units: bytes, bits, nanoseconds,
// picojoules, milliwatts (1 mW x 1 ns = 1 pJ).
//
// This header is the one place a spec is validated: HardwareSpec::validate()
// checks value domains, and from_fields() (which the Python loader uses via
// star._core) also refuses unknown, missing and repeated field names. Every
// error is a std::invalid_argument whose message names the field.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace star {

struct HardwareSpec {
  std::string name = "custom";

  // On-chip SRAM holding the resident network's weights and biases.
  std::uint64_t sram_bytes = 0;         // capacity
  std::uint64_t sram_access_bits = 64;  // width of one SRAM read / write access
  double sram_read_energy_pj = 0.0;     // per access of sram_access_bits
  double sram_write_energy_pj = 0.0;    // per access of sram_access_bits

  // Serial link that loads weights from off-chip memory.
  double spi_ns_per_transfer = 0.0;         // one transfer (clock cycle)
  std::uint64_t spi_bits_per_transfer = 1;  // bits per lane per transfer
  std::uint64_t spi_lanes = 1;              // data lanes (1 SPI, 4 QSPI, 8 OSPI)
  double spi_setup_ns_per_load = 0.0;       // command / address overhead per load (burst)
  double spi_energy_pj_per_byte = 0.0;

  // Datapath.
  bool supports_fp32 = false;
  bool supports_int16 = false;
  double mac_latency_ns_fp32 = 0.0;  // one step of parallel_macs MACs
  double mac_latency_ns_int16 = 0.0;
  std::uint64_t parallel_macs = 1;  // MACs per step
  double mac_energy_pj_fp32 = 0.0;  // per MAC
  double mac_energy_pj_int16 = 0.0;
  double activation_latency_ns = 0.0;  // one step of parallel_activations tanh
  std::uint64_t parallel_activations = 1;
  double activation_energy_pj = 0.0;  // per activation
  double static_power_mw = 0.0;       // drawn for the whole reported time

  enum class Kind { count, nonneg, positive, flag };
  struct Field {
    const char* name;
    Kind kind;
    const char* unit;
    double HardwareSpec::* real = nullptr;
    std::uint64_t HardwareSpec::* cnt = nullptr;
    bool HardwareSpec::* flg = nullptr;
  };

  // All numeric fields, in file order.
  static const std::vector<Field>& fields() {
    static const std::vector<Field> f = {
        {"sram_bytes", Kind::count, "bytes", nullptr, &HardwareSpec::sram_bytes, nullptr},
        {"sram_access_bits", Kind::count, "bits", nullptr, &HardwareSpec::sram_access_bits,
         nullptr},
        {"sram_read_energy_pj", Kind::nonneg, "pJ per access", &HardwareSpec::sram_read_energy_pj},
        {"sram_write_energy_pj", Kind::nonneg, "pJ per access",
         &HardwareSpec::sram_write_energy_pj},
        {"spi_ns_per_transfer", Kind::positive, "ns", &HardwareSpec::spi_ns_per_transfer},
        {"spi_bits_per_transfer", Kind::count, "bits per lane", nullptr,
         &HardwareSpec::spi_bits_per_transfer},
        {"spi_lanes", Kind::count, "lanes", nullptr, &HardwareSpec::spi_lanes},
        {"spi_setup_ns_per_load", Kind::nonneg, "ns", &HardwareSpec::spi_setup_ns_per_load},
        {"spi_energy_pj_per_byte", Kind::nonneg, "pJ per byte",
         &HardwareSpec::spi_energy_pj_per_byte},
        {"supports_fp32", Kind::flag, "bool", nullptr, nullptr, &HardwareSpec::supports_fp32},
        {"supports_int16", Kind::flag, "bool", nullptr, nullptr, &HardwareSpec::supports_int16},
        {"mac_latency_ns_fp32", Kind::nonneg, "ns per step", &HardwareSpec::mac_latency_ns_fp32},
        {"mac_latency_ns_int16", Kind::nonneg, "ns per step", &HardwareSpec::mac_latency_ns_int16},
        {"parallel_macs", Kind::count, "MACs per step", nullptr, &HardwareSpec::parallel_macs},
        {"mac_energy_pj_fp32", Kind::nonneg, "pJ per MAC", &HardwareSpec::mac_energy_pj_fp32},
        {"mac_energy_pj_int16", Kind::nonneg, "pJ per MAC", &HardwareSpec::mac_energy_pj_int16},
        {"activation_latency_ns", Kind::nonneg, "ns per step",
         &HardwareSpec::activation_latency_ns},
        {"parallel_activations", Kind::count, "activations per step", nullptr,
         &HardwareSpec::parallel_activations},
        {"activation_energy_pj", Kind::nonneg, "pJ per activation",
         &HardwareSpec::activation_energy_pj},
        {"static_power_mw", Kind::nonneg, "mW", &HardwareSpec::static_power_mw},
    };
    return f;
  }

  static const Field* find_field(const std::string& key) {
    for (const Field& f : fields()) {
      if (key == f.name) return &f;
    }
    return nullptr;
  }

  // Value of a field as a double (flags 0 / 1).
  double get(const std::string& key) const {
    const Field* f = find_field(key);
    if (f == nullptr) throw std::invalid_argument(unknown_message(key));
    if (f->real) return this->*(f->real);
    if (f->cnt) return static_cast<double>(this->*(f->cnt));
    return (this->*(f->flg)) ? 1.0 : 0.0;
  }

  // Set one field from a number, checking that it has the field's type
  // (counts: whole numbers >= 1; flags: 0 or 1). Domain checks beyond the
  // type are validate()'s.
  void set(const std::string& key, double v) {
    const Field* f = find_field(key);
    if (f == nullptr) throw std::invalid_argument(unknown_message(key));
    if (std::isnan(v)) throw std::invalid_argument(where(key) + "must be a number, got NaN");
    if (f->cnt) {
      if (!(v >= 1.0) || v > 9007199254740992.0 || v != std::floor(v)) {
        throw std::invalid_argument(where(key) + "must be a whole number >= 1, got " + num(v));
      }
      this->*(f->cnt) = static_cast<std::uint64_t>(v);
    } else if (f->flg) {
      if (v != 0.0 && v != 1.0)
        throw std::invalid_argument(where(key) + "must be true or false, got " + num(v));
      this->*(f->flg) = (v == 1.0);
    } else {
      this->*(f->real) = v;
    }
  }

  // Build from (field, value) pairs: every field exactly once, no others.
  static HardwareSpec from_fields(const std::vector<std::pair<std::string, double>>& values,
                                  const std::string& spec_name = "custom") {
    HardwareSpec s;
    s.name = spec_name;
    std::vector<bool> seen(fields().size(), false);
    for (const auto& kv : values) {
      const Field* f = find_field(kv.first);
      if (f == nullptr) throw std::invalid_argument(s.unknown_message(kv.first));
      const std::size_t idx = static_cast<std::size_t>(f - fields().data());
      if (seen[idx]) throw std::invalid_argument(s.where(kv.first) + "is given twice");
      seen[idx] = true;
      s.set(kv.first, kv.second);
    }
    for (std::size_t i = 0; i < seen.size(); ++i) {
      if (!seen[i]) throw std::invalid_argument(s.where(fields()[i].name) + "is missing");
    }
    s.validate();
    return s;
  }

  // Throws std::invalid_argument naming the first bad field.
  void validate() const {
    for (const Field& f : fields()) {
      if (f.real) {
        const double v = this->*(f.real);
        if (!std::isfinite(v))
          throw std::invalid_argument(where(f.name) + "must be finite, got " + num(v));
        if (f.kind == Kind::positive && !(v > 0.0)) {
          throw std::invalid_argument(where(f.name) + "must be > 0, got " + num(v));
        }
        if (f.kind == Kind::nonneg && !(v >= 0.0)) {
          throw std::invalid_argument(where(f.name) + "must be >= 0, got " + num(v));
        }
      } else if (f.cnt) {
        if (this->*(f.cnt) < 1) {
          throw std::invalid_argument(where(f.name) + "must be >= 1, got " +
                                      std::to_string(this->*(f.cnt)));
        }
      }
    }
    // Derived quantities the cost model divides by: their product must not wrap around
    // (2^32 bits x 2^32 lanes is 0 in 64 bits, and a division by it kills the process).
    std::uint64_t bits_per_transfer = 0;
    if (__builtin_mul_overflow(spi_bits_per_transfer, spi_lanes, &bits_per_transfer) ||
        bits_per_transfer > (std::uint64_t(1) << 53)) {
      throw std::invalid_argument(where("spi_bits_per_transfer") +
                                  "x spi_lanes must be at most 2^53 bits per "
                                  "transfer, got " +
                                  std::to_string(spi_bits_per_transfer) + " x " +
                                  std::to_string(spi_lanes));
    }
    if (!supports_fp32 && !supports_int16) {
      throw std::invalid_argument(where("supports_fp32") +
                                  "and supports_int16 are both false; "
                                  "the accelerator must run at least one precision");
    }
  }

 private:
  std::string where(const std::string& key) const {
    return "hardware spec '" + name + "': field '" + key + "' ";
  }
  std::string unknown_message(const std::string& key) const {
    std::string known;
    for (const Field& f : fields()) known += (known.empty() ? "" : ", ") + std::string(f.name);
    return "hardware spec '" + name + "': unknown field '" + key + "' (known: " + known + ")";
  }
  static std::string num(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
  }
};

}  // namespace star
