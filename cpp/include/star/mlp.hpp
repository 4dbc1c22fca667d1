// The actor networks STAR deploys: fully connected, tanh on every hidden layer,
// linear output (paper IV-A: 4 hidden layers of K units; any sizes work here).
//
//   Fp32Mlp   float32 weights, float32 arithmetic (Eigen).
//   Int16Mlp  int16 weights and activations, exact integer arithmetic with the
//             formats, rounding and saturation of star/fixed_point.hpp and the
//             tanh unit of star/tanh_unit.hpp; bit-exact with the NumPy
//             reference in python/star/quantize.py and with the C header that
//             python/star/export.py writes.
//
// Layer l computes y = W_l x + b_l with W_l of shape (out, in), row-major.
// Networks are immutable once built and carry an identity (id()) that the
// accelerator emulator uses to know which network is resident in its SRAM.
//
// Run-time calls (forward*) never throw and never allocate once their
// Workspace has grown to the network's size; they return a Status.
// Constructors validate and throw std::invalid_argument with a message that
// names the layer and the field.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "star/fixed_point.hpp"
#include "star/fp32_kernels.hpp"
#include "star/int16_kernels.hpp"
#include "star/tanh_unit.hpp"

namespace star {

enum class Precision : int { fp32 = 0, int16 = 1 };

inline const char* precision_name(Precision p) noexcept {
  return p == Precision::fp32 ? "fp32" : "int16";
}

// Stored bytes per parameter (weights and biases alike): fp32 4, int16 2.
inline constexpr int bytes_per_param(Precision p) noexcept { return p == Precision::fp32 ? 4 : 2; }

// Outcome of a run-time call.
enum class Status : int {
  ok = 0,
  non_finite_input = 1,         // an input element is NaN or +-inf
  precision_not_supported = 2,  // accelerator: the spec cannot run this precision
  count_overflow = 3,           // accelerator: a count of this call would pass 2^64
};

inline const char* status_message(Status s) noexcept {
  switch (s) {
    case Status::ok:
      return "ok";
    case Status::non_finite_input:
      return "input is not finite (NaN or inf)";
    case Status::precision_not_supported:
      return "the hardware spec does not support this network's precision";
    case Status::count_overflow:
      return "the accelerator's counts would overflow 64 bits (too many inferences for one "
             "account; reset_counters() between very long runs)";
  }
  return "unknown status";
}

struct LayerShape {
  int in = 0;
  int out = 0;
  bool tanh = false;  // tanh after this layer (all layers but the last)
};

namespace detail {

inline std::uint64_t next_network_id() noexcept {
  static std::atomic<std::uint64_t> counter{1};
  return counter.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace detail

// Scratch memory for forward passes; one per thread (a network is shared and
// immutable, a Workspace is not). Grows on first use with a network and is
// reused after that, so later calls do not allocate.
class Workspace {
 public:
  std::int16_t* i16(int slot, std::size_t n) { return grow(i16_[slot], n); }
  std::int64_t* i64(int slot, std::size_t n) { return grow(i64_[slot], n); }
  float* f32(int slot, std::size_t n) { return grow(f32_[slot], n); }

 private:
  template <class T>
  static T* grow(std::vector<T>& v, std::size_t n) {
    if (v.size() < n) v.resize(n, T{});  // zero-filled
    return v.data();
  }
  std::vector<std::int16_t> i16_[7];
  std::vector<std::int64_t> i64_[1];
  std::vector<float> f32_[3];
};

// Shape bookkeeping shared by both precisions.
class MlpShape {
 public:
  MlpShape() = default;
  explicit MlpShape(std::vector<LayerShape> layers) : layers_(std::move(layers)) {
    if (layers_.empty()) throw std::invalid_argument("a network needs at least one layer");
    for (std::size_t l = 0; l < layers_.size(); ++l) {
      const LayerShape& s = layers_[l];
      const std::string where = "layer " + std::to_string(l);
      if (s.in < 1 || s.out < 1) {
        throw std::invalid_argument(where + ": in and out must be >= 1, got in=" +
                                    std::to_string(s.in) + " out=" + std::to_string(s.out));
      }
      if (s.in > kMaxFanIn || s.out > kMaxFanIn) {
        throw std::invalid_argument(where + ": width above the supported maximum " +
                                    std::to_string(kMaxFanIn));
      }
      if (l > 0 && s.in != layers_[l - 1].out) {
        throw std::invalid_argument(
            where + ": in=" + std::to_string(s.in) +
            " does not match the previous layer's out=" + std::to_string(layers_[l - 1].out));
      }
      layers_[l].tanh = (l + 1 < layers_.size());
    }
  }
  const std::vector<LayerShape>& layers() const noexcept { return layers_; }
  int num_layers() const noexcept { return static_cast<int>(layers_.size()); }
  int input_dim() const noexcept { return layers_.front().in; }
  int output_dim() const noexcept { return layers_.back().out; }
  int max_width() const noexcept {
    int m = 0;
    for (const auto& s : layers_) m = std::max({m, s.in, s.out});
    return m;
  }
  // Weights plus biases: sum over layers of in * out + out.
  std::uint64_t num_params() const noexcept {
    std::uint64_t n = 0;
    for (const auto& s : layers_)
      n += std::uint64_t(s.in) * std::uint64_t(s.out) + std::uint64_t(s.out);
    return n;
  }
  // Multiply-accumulates of one inference: sum of in * out (bias adds not counted).
  std::uint64_t macs() const noexcept {
    std::uint64_t n = 0;
    for (const auto& s : layers_) n += std::uint64_t(s.in) * std::uint64_t(s.out);
    return n;
  }
  // tanh evaluations of one inference: the hidden layers' outputs.
  std::uint64_t activations() const noexcept {
    std::uint64_t n = 0;
    for (const auto& s : layers_) n += s.tanh ? std::uint64_t(s.out) : 0;
    return n;
  }

 private:
  std::vector<LayerShape> layers_;
};

// ---------------------------------------------------------------------------- fp32

// One float layer as given by the user: W (out x in) row-major, b (out).
struct Fp32Layer {
  int in = 0;
  int out = 0;
  std::vector<float> weight;
  std::vector<float> bias;
};

class Fp32Mlp {
 public:
  static constexpr Precision kPrecision = Precision::fp32;

  explicit Fp32Mlp(std::vector<Fp32Layer> layers, std::string tag = {})
      : shape_(shapes_of(layers)), id_(detail::next_network_id()), tag_(std::move(tag)) {
    for (std::size_t l = 0; l < layers.size(); ++l) {
      const Fp32Layer& L = layers[l];
      check_sizes(l, L.weight.size(), L.bias.size(), L.in, L.out);
      for (float v : L.weight) {
        if (!std::isfinite(v))
          throw std::invalid_argument("layer " + std::to_string(l) + ": weight is not finite");
      }
      for (float v : L.bias) {
        if (!std::isfinite(v))
          throw std::invalid_argument("layer " + std::to_string(l) + ": bias is not finite");
      }
      W_.emplace_back(Eigen::Map<const RowMatrix>(L.weight.data(), L.out, L.in));
      b_.emplace_back(Eigen::Map<const Eigen::VectorXf>(L.bias.data(), L.out));
      if (cpu_has_avx2()) packed_.emplace_back(L.weight.data(), L.bias.data(), L.in, L.out);
    }
  }

  Precision precision() const noexcept { return kPrecision; }
  const MlpShape& shape() const noexcept { return shape_; }
  int input_dim() const noexcept { return shape_.input_dim(); }
  int output_dim() const noexcept { return shape_.output_dim(); }
  std::uint64_t num_params() const noexcept { return shape_.num_params(); }
  std::uint64_t param_bytes() const noexcept { return num_params() * bytes_per_param(kPrecision); }
  std::uint64_t id() const noexcept { return id_; }
  const std::string& tag() const noexcept { return tag_; }

  // Copy of layer l as given.
  Fp32Layer layer(int l) const {
    const LayerShape& s = shape_.layers().at(static_cast<std::size_t>(l));
    Fp32Layer L;
    L.in = s.in;
    L.out = s.out;
    L.weight.resize(std::size_t(s.in) * s.out);
    L.bias.resize(std::size_t(s.out));
    Eigen::Map<RowMatrix>(L.weight.data(), s.out, s.in) = W_[std::size_t(l)];
    Eigen::Map<Eigen::VectorXf>(L.bias.data(), s.out) = b_[std::size_t(l)];
    return L;
  }

  // x: n rows of input_dim floats; y: n rows of output_dim floats. Where the
  // CPU runs AVX2, batches of 4 or more rows use the 16-sample block kernel
  // and smaller ones the one-sample kernel; elsewhere blocks of rows go
  // through Eigen's matrix products. On a non-finite
  // input, returns Status::non_finite_input and sets *bad_row (if given); y is
  // then unspecified.
  Status forward(const float* x, std::size_t n, float* y, Workspace& ws,
                 std::size_t* bad_row = nullptr) const noexcept {
    const std::size_t nin = std::size_t(input_dim());
    const std::size_t bad = first_non_finite(x, n * nin);
    if (bad < n * nin) {
      if (bad_row) *bad_row = bad / nin;
      return Status::non_finite_input;
    }
    if (n >= 4 ? forward_blocks(x, n, y, ws) : forward_single(x, n, y, ws)) return Status::ok;
    constexpr std::size_t kBlock = 64;
    const std::size_t width = std::size_t(shape_.max_width());
    float* buf[2] = {ws.f32(0, width * kBlock), ws.f32(1, width * kBlock)};
    for (std::size_t r0 = 0; r0 < n; r0 += kBlock) {
      const Eigen::Index m = static_cast<Eigen::Index>(std::min(kBlock, n - r0));
      const float* cur = x + r0 * nin;
      for (std::size_t l = 0; l < W_.size(); ++l) {
        const LayerShape& s = shape_.layers()[l];
        const bool last = (l + 1 == W_.size());
        float* dst = last ? y + r0 * std::size_t(s.out) : buf[l % 2];
        Eigen::Map<const Eigen::MatrixXf> X(cur, s.in, m);  // column-major = row-major (m, in)
        Eigen::Map<Eigen::MatrixXf> Y(dst, s.out, m);
        if (m == 1) {
          Y.col(0).noalias() = W_[l] * X.col(0);
        } else {
          Y.noalias() = W_[l] * X;
        }
        Y.colwise() += b_[l];
        if (s.tanh) Y.array() = Y.array().tanh();
        cur = dst;
      }
    }
    return Status::ok;
  }

 private:
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  static std::size_t first_non_finite(const float* x, std::size_t n) noexcept {
#if defined(STAR_HAVE_AVX2_KERNELS)
    if (use_avx2()) return detail::avx2::first_non_finite(x, n);
#endif
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(x[i])) return i;
    }
    return n;
  }

  // forward row by row with the AVX2 one-sample kernel; false (nothing done)
  // where it does not run.
  bool forward_single([[maybe_unused]] const float* x, [[maybe_unused]] std::size_t n,
                      [[maybe_unused]] float* y, [[maybe_unused]] Workspace& ws) const noexcept {
#if defined(STAR_HAVE_AVX2_KERNELS)
    if (!use_avx2()) return false;  // packed_ exists wherever use_avx2() can hold
    const std::size_t width = std::size_t(shape_.max_width()) + 8;
    float* buf[2] = {ws.f32(0, width), ws.f32(1, width)};
    const std::size_t nin = std::size_t(input_dim());
    const std::size_t nout = std::size_t(output_dim());
    for (std::size_t r = 0; r < n; ++r) {
      const float* cur = x + r * nin;
      for (std::size_t l = 0; l < W_.size(); ++l) {
        const LayerShape& s = shape_.layers()[l];
        const detail::Fp32Packed& P = packed_[l];
        detail::avx2::f32_layer_single(P.w.data(), P.b.data(), s.in, P.ng, s.tanh, cur, buf[l % 2]);
        cur = buf[l % 2];
      }
      std::copy_n(cur, nout, y + r * nout);
    }
    return true;
#endif
    return false;
  }

  // forward with a block kernel (AVX-512's where it runs, else AVX2's); false
  // (nothing done) where none runs.
  bool forward_blocks([[maybe_unused]] const float* x, [[maybe_unused]] std::size_t n,
                      [[maybe_unused]] float* y, [[maybe_unused]] Workspace& ws) const noexcept {
#if defined(STAR_HAVE_AVX2_KERNELS)
    if (!use_avx2()) return false;
    if (use_avx512()) {
      constexpr int B = detail::avx512::kFp32Block;
      // room for a last row group of 8 rows past max_width
      const std::size_t width = std::size_t(B) * (std::size_t(shape_.max_width()) + 8);
      float* blk[2] = {ws.f32(0, width), ws.f32(1, width)};
      const int nin = input_dim();
      const int nout = output_dim();
      float* ytmp = ws.f32(2, std::size_t(B) * std::size_t(nout));
      for (std::size_t r0 = 0; r0 < n; r0 += B) {
        const int m = static_cast<int>(std::min<std::size_t>(B, n - r0));
        detail::avx512::fill_block_f32(x + r0 * std::size_t(nin), m, nin, blk[0]);
        for (std::size_t l = 0; l < W_.size(); ++l) {
          const LayerShape& s = shape_.layers()[l];
          const bool last = (l + 1 == W_.size());
          const detail::Fp32Packed& P = packed_[l];
          detail::avx512::f32_layer_block(P.w.data(), P.b.data(), s.in, s.out, s.tanh, blk[l % 2],
                                          last ? nullptr : blk[1 - l % 2], ytmp, nout);
        }
        std::copy_n(ytmp, std::size_t(m) * std::size_t(nout), y + r0 * std::size_t(nout));
      }
      return true;
    }
    constexpr int B = detail::avx2::kFp32Block;
    const std::size_t width = std::size_t(B) * std::size_t(shape_.max_width());
    float* blk[2] = {ws.f32(0, width), ws.f32(1, width)};
    const int nin = input_dim();
    const int nout = output_dim();
    float* ytmp = ws.f32(2, std::size_t(B) * std::size_t(nout));
    for (std::size_t r0 = 0; r0 < n; r0 += B) {
      const int m = static_cast<int>(std::min<std::size_t>(B, n - r0));
      detail::avx2::fill_block_f32(x + r0 * std::size_t(nin), m, nin, blk[0]);
      for (std::size_t l = 0; l < W_.size(); ++l) {
        const LayerShape& s = shape_.layers()[l];
        const bool last = (l + 1 == W_.size());
        detail::avx2::f32_layer_block(W_[l].data(), b_[l].data(), s.in, s.out, s.tanh, blk[l % 2],
                                      last ? nullptr : blk[1 - l % 2], ytmp, nout);
      }
      std::copy_n(ytmp, std::size_t(m) * std::size_t(nout), y + r0 * std::size_t(nout));
    }
    return true;
#endif
    return false;
  }

  static std::vector<LayerShape> shapes_of(const std::vector<Fp32Layer>& layers) {
    std::vector<LayerShape> s;
    for (const auto& L : layers) s.push_back({L.in, L.out, false});
    return s;
  }
  static void check_sizes(std::size_t l, std::size_t nw, std::size_t nb, int in, int out) {
    if (nw != std::size_t(in) * std::size_t(out)) {
      throw std::invalid_argument(
          "layer " + std::to_string(l) + ": weight has " + std::to_string(nw) +
          " elements, expected out*in = " + std::to_string(out) + "*" + std::to_string(in));
    }
    if (nb != std::size_t(out)) {
      throw std::invalid_argument("layer " + std::to_string(l) + ": bias has " +
                                  std::to_string(nb) +
                                  " elements, expected out = " + std::to_string(out));
    }
  }

  MlpShape shape_;
  std::uint64_t id_;
  std::string tag_;
  std::vector<RowMatrix> W_;
  std::vector<Eigen::VectorXf> b_;
  std::vector<detail::Fp32Packed> packed_;  // for the one-sample kernel, where the CPU has AVX2
};

// ---------------------------------------------------------------------------- int16

// One quantised layer: W (out x in) row-major int16 with weight_frac
// fractional bits, b (out) int16 with bias_frac fractional bits.
struct Int16Layer {
  int in = 0;
  int out = 0;
  std::vector<std::int16_t> weight;
  std::vector<std::int16_t> bias;
  int weight_frac = 0;
  int bias_frac = 0;
};

class Int16Mlp {
 public:
  static constexpr Precision kPrecision = Precision::int16;

  // input_frac: fractional bits of the quantised input; output_frac: of the
  // output. Hidden formats are fixed (Q3.12 into tanh, Q0.15 out of it).
  Int16Mlp(std::vector<Int16Layer> layers, int input_frac, int output_frac, std::string tag = {})
      : shape_(shapes_of(layers)),
        id_(detail::next_network_id()),
        tag_(std::move(tag)),
        input_frac_(input_frac),
        output_frac_(output_frac) {
    check_frac("input_frac", input_frac);
    check_frac("output_frac", output_frac);
    for (std::size_t l = 0; l < layers.size(); ++l) {
      Int16Layer& L = layers[l];
      const std::string where = "layer " + std::to_string(l);
      if (L.weight.size() != std::size_t(L.in) * std::size_t(L.out)) {
        throw std::invalid_argument(where + ": weight has " + std::to_string(L.weight.size()) +
                                    " elements, expected out*in = " + std::to_string(L.out) + "*" +
                                    std::to_string(L.in));
      }
      if (L.bias.size() != std::size_t(L.out)) {
        throw std::invalid_argument(where + ": bias has " + std::to_string(L.bias.size()) +
                                    " elements, expected out = " + std::to_string(L.out));
      }
      check_frac(where + " weight_frac", L.weight_frac);
      check_frac(where + " bias_frac", L.bias_frac);
      for (std::int16_t w : L.weight) {
        if (w < kWeightMin) {
          throw std::invalid_argument(where +
                                      ": weight -32768 is not allowed (weights are symmetric, "
                                      "|w| <= 32767)");
        }
      }
      Packed P;
      P.in_frac = (l == 0) ? input_frac : kHiddenFrac;
      P.out_frac = (l + 1 == layers.size()) ? output_frac : kTanhInFrac;
      P.weight_frac = L.weight_frac;
      P.bias_frac = L.bias_frac;
      P.bias_shift = P.in_frac + L.weight_frac - L.bias_frac;
      P.shift = P.in_frac + L.weight_frac - P.out_frac;
      if (P.bias_shift < 0 || P.bias_shift > kMaxBiasShift) {
        throw std::invalid_argument(where + ": bias_frac=" + std::to_string(L.bias_frac) +
                                    " must lie in [in_frac + weight_frac - " +
                                    std::to_string(kMaxBiasShift) + ", in_frac + weight_frac] = [" +
                                    std::to_string(P.in_frac + L.weight_frac - kMaxBiasShift) +
                                    ", " + std::to_string(P.in_frac + L.weight_frac) + "]");
      }
      P.weight = detail::PackedWeights(L.weight.data(), L.in, L.out);
      P.bias = L.bias;
      P.bias_acc.resize(std::size_t(L.out));
      // Largest |partial sum| any input can give: |bias| + 32768 sum |w|, per row.
      double bound = 0.0;
      for (int o = 0; o < L.out; ++o) {
        P.bias_acc[std::size_t(o)] =
            static_cast<std::int64_t>(L.bias[std::size_t(o)]) * (std::int64_t(1) << P.bias_shift);
        double l1 = 0.0;
        for (int i = 0; i < L.in; ++i)
          l1 += std::abs(double(L.weight[std::size_t(o) * std::size_t(L.in) + std::size_t(i)]));
        bound = std::max(bound, std::abs(double(P.bias_acc[std::size_t(o)])) + 32768.0 * l1);
      }
      const double h = P.shift > 0 ? std::ldexp(1.0, P.shift - 1) : 0.0;
      const bool f64 = bound + h < std::ldexp(1.0, 52);  // a margin of 2x under 2^53
      P.hi_lo = detail::hi_lo_split(P.shift, P.weight.max_chunks, bound);
      P.sums = P.hi_lo > 0 ? BlockSums::int32_parts : f64 ? BlockSums::float64 : BlockSums::int64;
      all_int32_parts_ = all_int32_parts_ && P.sums == BlockSums::int32_parts;
      packed_.push_back(std::move(P));
    }
  }

  Precision precision() const noexcept { return kPrecision; }
  const MlpShape& shape() const noexcept { return shape_; }
  int input_dim() const noexcept { return shape_.input_dim(); }
  int output_dim() const noexcept { return shape_.output_dim(); }
  std::uint64_t num_params() const noexcept { return shape_.num_params(); }
  std::uint64_t param_bytes() const noexcept { return num_params() * bytes_per_param(kPrecision); }
  std::uint64_t id() const noexcept { return id_; }
  const std::string& tag() const noexcept { return tag_; }
  int input_frac() const noexcept { return input_frac_; }
  int output_frac() const noexcept { return output_frac_; }

  // Formats of layer l: fractional bits of its input and of its requantised
  // output, the accumulator's right shift and the bias's left shift.
  struct LayerFormat {
    int in_frac, weight_frac, bias_frac, out_frac, shift, bias_shift;
  };
  LayerFormat format(int l) const {
    const Packed& P = packed_.at(static_cast<std::size_t>(l));
    return {P.in_frac, P.weight_frac, P.bias_frac, P.out_frac, P.shift, P.bias_shift};
  }

  // How the batched kernel holds layer l's exact sums (the results are the
  // same; the tests use this to cover every path).
  using BlockSums = detail::BlockSums;
  BlockSums block_sums(int l) const { return packed_.at(static_cast<std::size_t>(l)).sums; }

  // Copy of layer l as given.
  Int16Layer layer(int l) const {
    const Packed& P = packed_.at(static_cast<std::size_t>(l));
    const LayerShape& s = shape_.layers()[std::size_t(l)];
    Int16Layer L;
    L.in = s.in;
    L.out = s.out;
    L.weight_frac = P.weight_frac;
    L.bias_frac = P.bias_frac;
    L.bias = P.bias;
    L.weight.resize(std::size_t(s.in) * s.out);
    for (int o = 0; o < s.out; ++o) {
      for (int i = 0; i < s.in; ++i)
        L.weight[std::size_t(o) * std::size_t(s.in) + std::size_t(i)] = P.weight.at(o, i);
    }
    return L;
  }

  // Quantise n rows of float input to int16 (input_frac). Refuses NaN / inf.
  Status quantize_inputs(const float* x, std::size_t n, std::int16_t* q,
                         std::size_t* bad_row = nullptr) const noexcept {
    const std::size_t total = n * std::size_t(input_dim());
    const bool finite = detail::quantize_floats(x, total, input_frac_, q);
    if (finite) return Status::ok;
    for (std::size_t i = 0; i < total; ++i) {
      if (quantize_input(x[i], input_frac_, q + i) != QuantizeResult::ok) {
        if (bad_row) *bad_row = i / std::size_t(input_dim());
        break;
      }
    }
    return Status::non_finite_input;
  }

  // The integer network: n rows of int16 input (input_frac) -> n rows of
  // int16 output (output_frac). Every int16 input is valid. Batches of 4 or
  // more rows use the 8-sample block kernel where the CPU runs it.
  void forward_q(const std::int16_t* xq, std::size_t n, std::int16_t* yq,
                 Workspace& ws) const noexcept {
    if (n >= std::size_t(detail::kBlock) / 2 && forward_q_blocks(xq, n, yq, ws)) return;
    // Room for every layer's 2 * pairs inputs and 8 * groups accumulators.
    const std::size_t width = std::size_t(shape_.max_width()) + 8;
    std::int16_t* xbuf = ws.i16(0, width);
    std::int16_t* buf[2] = {ws.i16(1, width), ws.i16(2, width)};
    std::int64_t* acc = ws.i64(0, width);
    const std::size_t nin = std::size_t(input_dim());
    const std::size_t nout = std::size_t(output_dim());
    for (std::size_t r = 0; r < n; ++r) {
      // An odd tail lane past the input meets a zero weight, whatever it holds.
      std::copy_n(xq + r * nin, nin, xbuf);
      const std::int16_t* cur = xbuf;
      for (std::size_t l = 0; l < packed_.size(); ++l) {
        const Packed& P = packed_[l];
        const LayerShape& s = shape_.layers()[l];
        std::int16_t* dst = (l + 1 == packed_.size()) ? yq + r * nout : buf[l % 2];
        detail::layer_single(P.weight, cur, acc, P.bias_acc.data(), P.shift, s.tanh, dst);
        cur = dst;
      }
    }
  }

  // The same network as forward_q, as plain loops (the definition the fast
  // paths are tested against; allocates, for tests only).
  void forward_q_reference(const std::int16_t* xq, std::size_t n, std::int16_t* yq) const {
    std::vector<std::int16_t> cur, next;
    for (std::size_t r = 0; r < n; ++r) {
      cur.assign(xq + r * std::size_t(input_dim()), xq + (r + 1) * std::size_t(input_dim()));
      for (std::size_t l = 0; l < packed_.size(); ++l) {
        const Packed& P = packed_[l];
        const LayerShape& s = shape_.layers()[l];
        next.assign(std::size_t(s.out), 0);
        for (int o = 0; o < s.out; ++o) {
          std::int64_t acc = P.bias_acc[std::size_t(o)];
          for (int i = 0; i < s.in; ++i) {
            acc += std::int32_t(P.weight.at(o, i)) * std::int32_t(cur[std::size_t(i)]);
          }
          const std::int16_t z = requantize(acc, P.shift);
          next[std::size_t(o)] = s.tanh ? tanh_q15(z) : z;
        }
        cur.swap(next);
      }
      std::copy(cur.begin(), cur.end(), yq + r * std::size_t(output_dim()));
    }
  }

  // Float in, float out: quantise, forward_q, dequantise (exact).
  Status forward(const float* x, std::size_t n, float* y, Workspace& ws,
                 std::size_t* bad_row = nullptr) const noexcept {
    const std::size_t nin = std::size_t(input_dim());
    const std::size_t nout = std::size_t(output_dim());
    constexpr std::size_t kBlock = 64;
    std::int16_t* xq = ws.i16(5, kBlock * nin);
    std::int16_t* yq = ws.i16(6, kBlock * nout);
    const float scale = 1.0f / static_cast<float>(pow2(output_frac_));
    for (std::size_t r0 = 0; r0 < n; r0 += kBlock) {
      const std::size_t m = std::min(kBlock, n - r0);
      if (quantize_inputs(x + r0 * nin, m, xq, bad_row) != Status::ok) {
        if (bad_row) *bad_row += r0;
        return Status::non_finite_input;
      }
      forward_q(xq, m, yq, ws);
      float* yr = y + r0 * nout;
      for (std::size_t i = 0; i < m * nout; ++i) yr[i] = static_cast<float>(yq[i]) * scale;
    }
    return Status::ok;
  }

 private:
  struct Packed {
    int in_frac = 0, out_frac = 0, weight_frac = 0, bias_frac = 0, shift = 0, bias_shift = 0;
    detail::PackedWeights weight;
    std::vector<std::int16_t> bias;
    std::vector<std::int64_t> bias_acc;                 // bias << bias_shift
    detail::BlockSums sums = detail::BlockSums::int64;  // the block kernel's running sums
    int hi_lo = 0;  // their split bit where they are int32 parts
  };

  static std::vector<LayerShape> shapes_of(const std::vector<Int16Layer>& layers) {
    std::vector<LayerShape> s;
    for (const auto& L : layers) s.push_back({L.in, L.out, false});
    return s;
  }
  static void check_frac(const std::string& what, int f) {
    if (f < kMinFrac || f > kMaxFrac) {
      throw std::invalid_argument(what + "=" + std::to_string(f) + " must lie in [" +
                                  std::to_string(kMinFrac) + ", " + std::to_string(kMaxFrac) + "]");
    }
  }

  // forward_q with a block kernel; false (nothing done) where none runs (the
  // scalar kernel).
  bool forward_q_blocks([[maybe_unused]] const std::int16_t* xq, [[maybe_unused]] std::size_t n,
                        [[maybe_unused]] std::int16_t* yq,
                        [[maybe_unused]] Workspace& ws) const noexcept {
#if defined(STAR_HAVE_NEON_KERNELS)
    if (active_kernel() == Kernel::neon && all_int32_parts_) {
      run_blocks<detail::kBlock, 4>(xq, n, yq, ws, &detail::neon::fill_block,
                                    &detail::neon::layer_block);
      return true;
    }
#endif
#if defined(STAR_HAVE_X86_KERNELS)
    switch (active_kernel()) {
      case Kernel::scalar:
      case Kernel::neon:
        return false;
      case Kernel::avx2:
        run_blocks<detail::kBlock, 4>(xq, n, yq, ws, &detail::avx2::fill_block,
                                      &detail::avx2::layer_block);
        return true;
      case Kernel::avxvnni:
        run_blocks<detail::kBlock, 4>(xq, n, yq, ws, &detail::avxvnni::fill_block,
                                      &detail::avxvnni::layer_block);
        return true;
      case Kernel::avx512:
        run_blocks<detail::kBlock512, 8>(xq, n, yq, ws, &detail::avx512::fill_block,
                                         &detail::avx512::layer_block);
        return true;
      case Kernel::avx512vnni:
        run_blocks<detail::kBlock512, 8>(xq, n, yq, ws, &detail::avx512vnni::fill_block,
                                         &detail::avx512vnni::layer_block);
        return true;
    }
#endif
    return false;
  }

  // The block loop of forward_q_blocks: B samples a block, the last layer's
  // rows written RS at a time (its output stride a multiple of RS).
  using FillFn = void (*)(const std::int16_t*, int, int, std::int16_t*) noexcept;
  using LayerFn = void (*)(const detail::BlockLayer&, const std::int16_t*, std::int16_t*,
                           std::int16_t*, int) noexcept;
  template <int B, int RS>
  void run_blocks(const std::int16_t* xq, std::size_t n, std::int16_t* yq, Workspace& ws,
                  FillFn fill, LayerFn layer_fn) const noexcept {
    // 2 B elements per feature pair, and room for a last row group's pairs.
    const std::size_t blk =
        std::size_t(2 * B) * std::size_t(detail::num_pairs(shape_.max_width()) + 4);
    std::int16_t* cur[2] = {ws.i16(0, blk), ws.i16(1, blk)};
    const int nin = input_dim();
    const int nout = output_dim();
    const int ystride = (nout + RS - 1) / RS * RS;
    std::int16_t* ytmp = ws.i16(2, std::size_t(B) * std::size_t(ystride));
    for (std::size_t r0 = 0; r0 < n; r0 += B) {
      const int m = static_cast<int>(std::min<std::size_t>(B, n - r0));
      fill(xq + r0 * std::size_t(nin), m, nin, cur[0]);
      for (std::size_t l = 0; l < packed_.size(); ++l) {
        const Packed& P = packed_[l];
        const detail::BlockLayer L{
            &P.weight, P.bias_acc.data(), P.shift, shape_.layers()[l].tanh, P.sums, P.hi_lo};
        const bool last = (l + 1 == packed_.size());
        layer_fn(L, cur[l % 2], last ? nullptr : cur[1 - l % 2], ytmp, ystride);
      }
      for (int s = 0; s < m; ++s) {
        std::copy_n(ytmp + std::size_t(s) * std::size_t(ystride), std::size_t(nout),
                    yq + (r0 + std::size_t(s)) * std::size_t(nout));
      }
    }
  }

  MlpShape shape_;
  std::uint64_t id_;
  std::string tag_;
  int input_frac_;
  int output_frac_;
  std::vector<Packed> packed_;
  bool all_int32_parts_ = true;  // every layer's block sums are int32 parts (the NEON kernel)
};

}  // namespace star
