// The one binding file: exposes cpp/include/star/ to Python as star._core.
//
// NumPy in, NumPy out. Batched calls take (N, width) arrays and release the
// GIL while they compute (above a small amount of work, where releasing it
// costs less than it frees). Wrong shapes, NaN / inf input and a network whose
// precision the hardware spec does not run raise ValueError.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <chrono>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "star/parallel.hpp"
#include "star/star.hpp"

namespace py = pybind11;

namespace {

py::array_t<std::int32_t> partition_of_batch(
    py::array_t<double, py::array::c_style | py::array::forcecast> xyz, std::int32_t P) {
  if (P < 1) throw py::value_error("P must be >= 1, got " + std::to_string(P));
  if (xyz.ndim() != 2 || xyz.shape(1) != 3) {
    throw py::value_error("xyz must have shape (N, 3)");
  }
  const py::ssize_t n = xyz.shape(0);
  py::array_t<std::int32_t> out(n);
  auto in = xyz.unchecked<2>();
  auto res = out.mutable_unchecked<1>();
  bool bad = false;
  py::ssize_t bad_row = 0;
  {
    py::gil_scoped_release release;
    // The boundaries once for a P of modest size, else computed per point.
    const bool table = P <= (1 << 20) && static_cast<py::ssize_t>(P) < 32 * n;
    const star::SectorTable dirs(table ? P : 1);
    for (py::ssize_t i = 0; i < n; ++i) {
      res(i) = table ? dirs.partition(in(i, 0), in(i, 1), in(i, 2))
                     : star::partition_of(in(i, 0), in(i, 1), in(i, 2), P);
      if (res(i) == star::kInvalidPartition && !bad) {
        bad = true;
        bad_row = i;
      }
    }
  }
  if (bad) {
    throw py::value_error("xyz row " + std::to_string(bad_row) + " is not finite (NaN or inf)");
  }
  return out;
}

// ---------------------------------------------------------------- helpers

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;

// Work (MACs) below which a call keeps the GIL: releasing and re-taking it
// costs more than such a call computes.
constexpr std::uint64_t kReleaseGilAboveMacs = 200000;

star::Workspace& thread_workspace() {
  static thread_local star::Workspace ws;
  return ws;
}

std::string shape_str(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// Rows of an input array: (width,) is one row, (N, width) is N rows.
std::size_t rows_of(const py::array& x, int width, const char* what) {
  if (x.ndim() == 1 && x.shape(0) == width) return 1;
  if (x.ndim() == 2 && x.shape(1) == width) return static_cast<std::size_t>(x.shape(0));
  throw py::value_error(std::string(what) + " must have shape (" + std::to_string(width) +
                        ",) or (N, " + std::to_string(width) + "), got " + shape_str(x));
}

template <class T>
py::array_t<T> make_output(const py::array& x, std::size_t n, int width) {
  if (x.ndim() == 1) return py::array_t<T>(py::ssize_t(width));
  return py::array_t<T>({py::ssize_t(n), py::ssize_t(width)});
}

[[noreturn]] void throw_status(star::Status st, std::size_t bad_row) {
  if (st == star::Status::non_finite_input) {
    throw py::value_error("input row " + std::to_string(bad_row) + " is not finite (NaN or inf)");
  }
  throw py::value_error(star::status_message(st));
}

template <class Net>
py::array_t<float> forward_float(const Net& net, const py::object& x_in, int threads) {
  if (threads < 0)
    throw py::value_error("threads must be >= 0 (0: all), got " + std::to_string(threads));
  FloatArray x = FloatArray::ensure(x_in);
  if (!x) throw py::value_error("input must be convertible to a float32 array");
  const std::size_t n = rows_of(x, net.input_dim(), "input");
  py::array_t<float> y = make_output<float>(x, n, net.output_dim());
  const float* xp = x.data();
  float* yp = y.mutable_data();
  std::size_t bad = 0;
  star::Status st;
  if (n * net.shape().macs() > kReleaseGilAboveMacs) {
    py::gil_scoped_release release;
    st = star::forward_parallel(net, xp, n, yp, static_cast<unsigned>(threads), thread_workspace(),
                                &bad);
  } else {
    st = net.forward(xp, n, yp, thread_workspace(), &bad);
  }
  if (st != star::Status::ok) throw_status(st, bad);
  return y;
}

py::list layer_sizes(const star::MlpShape& s) {
  py::list out;
  out.append(s.input_dim());
  for (const auto& l : s.layers()) out.append(l.out);
  return out;
}

// Float32 (out, in) and (out,) arrays -> Fp32Layer.
star::Fp32Layer to_fp32_layer(const py::handle& pair, std::size_t l) {
  auto t = py::reinterpret_borrow<py::sequence>(pair);
  if (py::len(t) != 2)
    throw py::value_error("layer " + std::to_string(l) + " must be a pair (W, b)");
  FloatArray W = FloatArray::ensure(t[0]);
  FloatArray b = FloatArray::ensure(t[1]);
  if (!W || !b)
    throw py::value_error("layer " + std::to_string(l) + ": W and b must be float arrays");
  if (W.ndim() != 2)
    throw py::value_error("layer " + std::to_string(l) + ": W must be 2-D (out, in), got " +
                          shape_str(W));
  if (b.ndim() != 1 || b.shape(0) != W.shape(0)) {
    throw py::value_error("layer " + std::to_string(l) + ": b must have shape (" +
                          std::to_string(W.shape(0)) + ",), got " + shape_str(b));
  }
  star::Fp32Layer L;
  L.out = static_cast<int>(W.shape(0));
  L.in = static_cast<int>(W.shape(1));
  L.weight.assign(W.data(), W.data() + W.size());
  L.bias.assign(b.data(), b.data() + b.size());
  return L;
}

// Integer array with values in int16 range -> vector<int16_t>.
std::vector<std::int16_t> to_int16_vector(const py::handle& obj, const std::string& what,
                                          py::array* shape_of) {
  py::array a = py::array::ensure(obj);
  if (!a) throw py::value_error(what + " must be an array");
  const char kind = a.dtype().kind();
  if (kind != 'i' && kind != 'u')
    throw py::value_error(what + " must have an integer dtype (int16), got " +
                          std::string(py::str(a.dtype())));
  auto a64 = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(a);
  std::vector<std::int16_t> v(static_cast<std::size_t>(a64.size()));
  const std::int64_t* p = a64.data();
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (p[i] < -32768 || p[i] > 32767)
      throw py::value_error(what + " has a value outside int16: " + std::to_string(p[i]));
    v[i] = static_cast<std::int16_t>(p[i]);
  }
  if (shape_of) *shape_of = a;
  return v;
}

template <class T>
py::array_t<T> vector_to_array(const std::vector<T>& v, std::vector<py::ssize_t> shape) {
  py::array_t<T> a(shape);
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

py::dict report_dict(const star::Report& r) {
  py::dict d;
  d["inferences"] = r.inferences;
  d["loads"] = r.loads;
  d["bytes_loaded"] = r.bytes_loaded;
  d["macs"] = r.macs;
  d["activations"] = r.activations;
  d["sram_reads"] = r.sram_reads;
  d["sram_writes"] = r.sram_writes;
  d["load_ns"] = r.load_ns;
  d["compute_ns"] = r.compute_ns;
  d["activation_ns"] = r.activation_ns;
  d["total_ns"] = r.total_ns();
  d["load_pj"] = r.load_pj;
  d["compute_pj"] = r.compute_pj;
  d["activation_pj"] = r.activation_pj;
  d["static_pj"] = r.static_pj;
  d["total_pj"] = r.total_pj();
  return d;
}

star::HardwareSpec spec_from_dict(const py::dict& d, const std::string& name) {
  std::vector<std::pair<std::string, double>> kv;
  for (auto item : d) {
    const std::string key = py::str(item.first);
    const py::handle v = item.second;
    const star::HardwareSpec::Field* f = star::HardwareSpec::find_field(key);
    const std::string where = "hardware spec '" + name + "': field '" + key + "' ";
    if (f != nullptr) {
      const bool is_bool = py::isinstance<py::bool_>(v);
      if (f->kind == star::HardwareSpec::Kind::flag) {
        if (!is_bool)
          throw py::value_error(where + "must be true or false, got " + std::string(py::repr(v)));
      } else if (is_bool || !(py::isinstance<py::int_>(v) || py::isinstance<py::float_>(v))) {
        throw py::value_error(where + "must be a number, got " + std::string(py::repr(v)));
      }
    }
    // Unknown names go through too: from_fields names them in its error.
    double value = 0.0;
    if (py::isinstance<py::bool_>(v) || py::isinstance<py::int_>(v) ||
        py::isinstance<py::float_>(v)) {
      // An int beyond a double's range (10**400) cannot be cast; say which field it is.
      const double as_float = PyFloat_AsDouble(v.ptr());
      if (as_float == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        throw py::value_error(where + "is too large for a number, got " +
                              std::string(py::repr(v)).substr(0, 40) + "...");
      }
      value = as_float;
    }
    kv.emplace_back(key, value);
  }
  return star::HardwareSpec::from_fields(kv, name);
}

py::dict spec_dict(const star::HardwareSpec& s) {
  py::dict d;
  for (const auto& f : star::HardwareSpec::fields()) {
    if (f.flg) {
      d[f.name] = py::bool_(s.*(f.flg));
    } else if (f.cnt) {
      d[f.name] = s.*(f.cnt);
    } else {
      d[f.name] = s.*(f.real);
    }
  }
  return d;
}

template <class Net>
py::tuple accel_infer(star::Accelerator& acc, const Net& net, const py::object& x_in) {
  if (!acc.supports(net.precision())) {
    throw py::value_error("hardware spec '" + acc.spec().name + "' does not run " +
                          star::precision_name(net.precision()) + " networks (supports_" +
                          star::precision_name(net.precision()) + " is false)");
  }
  py::array_t<float> y = forward_float(net, x_in, 1);
  const std::size_t n = (y.ndim() == 1) ? 1 : static_cast<std::size_t>(y.shape(0));
  star::Report r;
  // with the GIL held: the accelerator's state is not shared unguarded
  const star::Status st = acc.account(net, n, &r);
  if (st != star::Status::ok) throw py::value_error(star::status_message(st));
  return py::make_tuple(y, r);
}

template <class Net>
star::Report accel_load(star::Accelerator& acc, const Net& net) {
  star::Report r;
  if (acc.load(net, &r) != star::Status::ok) {
    throw py::value_error("hardware spec '" + acc.spec().name + "' does not run " +
                          star::precision_name(net.precision()) + " networks");
  }
  return r;
}

template <class Net>
star::Report accel_account(star::Accelerator& acc, const Net& net, std::uint64_t n) {
  star::Report r;
  const star::Status st = acc.account(net, n, &r);
  if (st == star::Status::count_overflow) throw py::value_error(star::status_message(st));
  if (st != star::Status::ok) {
    throw py::value_error("hardware spec '" + acc.spec().name + "' does not run " +
                          star::precision_name(net.precision()) + " networks");
  }
  return r;
}

template <class Net, class Cls>
void common_network_api(Cls& c) {
  c.def_property_readonly("input_dim", &Net::input_dim)
      .def_property_readonly("output_dim", &Net::output_dim)
      .def_property_readonly(
          "layer_sizes", [](const Net& n) { return layer_sizes(n.shape()); },
          "[in, hidden..., out] widths")
      .def_property_readonly("num_layers", [](const Net& n) { return n.shape().num_layers(); })
      .def_property_readonly("num_params", &Net::num_params,
                             "weights + biases: sum of in*out + out")
      .def_property_readonly("param_bytes", &Net::param_bytes,
                             "num_params * bytes per parameter (fp32 4, int16 2)")
      .def_property_readonly("nbytes", &Net::param_bytes, "same as param_bytes")
      .def_property_readonly(
          "macs", [](const Net& n) { return n.shape().macs(); }, "MACs of one inference")
      .def_property_readonly(
          "activations", [](const Net& n) { return n.shape().activations(); },
          "tanh evaluations of one inference")
      .def_property_readonly("precision",
                             [](const Net& n) { return star::precision_name(n.precision()); })
      .def_property_readonly("id", &Net::id, "identity the accelerator uses for residency")
      .def_property_readonly("tag", &Net::tag)
      .def("forward", &forward_float<Net>, py::arg("x"), py::arg("threads") = 1,
           "x float (in,) or (N, in) -> float32 (out,) or (N, out). threads: rows are split over "
           "this many threads (0: one per CPU; batches of at least 256 rows per thread). "
           "ValueError on a wrong width, NaN / inf input or threads < 0.");
}

// Peak int16 multiply-add rate of this CPU with the instruction the int16
// kernels use, accumulating in int32 (wrapping) in registers: an upper bound
// no exact kernel can beat. Returns MACs per second.
double mac_rate_probe(double seconds) {
  // the loop below cannot be interrupted: keep it short
  if (!(seconds > 0.0 && seconds <= 10.0)) {
    throw py::value_error("mac_rate_probe: seconds must be in (0, 10], got " +
                          std::to_string(seconds));
  }
  py::gil_scoped_release release;
  std::uint64_t macs = 0;
  const auto t0 = std::chrono::steady_clock::now();
  double elapsed = 0.0;
#if defined(STAR_HAVE_X86_KERNELS)
  if (star::use_avx2()) {
    // The active kernel's multiply-add: vpmaddwd + vpaddd or vpdpwssd, on ymm or zmm.
    std::int32_t (*burst)(long) noexcept = &star::detail::avx2::madd_burst;
    std::uint64_t per_step = star::detail::avx2::kBurstChains * 16;
    switch (star::active_kernel()) {
      case star::Kernel::avxvnni:
        burst = &star::detail::avxvnni::madd_burst;
        break;
      case star::Kernel::avx512:
        burst = &star::detail::avx512::madd_burst;
        per_step = star::detail::avx512::kBurstChains * 32;
        break;
      case star::Kernel::avx512vnni:
        burst = &star::detail::avx512vnni::madd_burst;
        per_step = star::detail::avx512vnni::kBurstChains * 32;
        break;
      default:
        break;
    }
    constexpr long kInner = 1 << 16;
    std::int32_t sink = 0;
    do {
      sink ^= burst(kInner);
      macs += std::uint64_t(kInner) * per_step;
      elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    } while (elapsed < seconds);
    volatile std::int32_t keep = sink;
    (void)keep;
    return static_cast<double>(macs) / elapsed;
  }
#endif
  constexpr int C = 8;
  std::int32_t acc[C] = {};
  std::int32_t w = 3;
  constexpr long kInner = 1 << 18;
  do {
    for (long i = 0; i < kInner; ++i) {
      for (int k = 0; k < C; ++k)
        acc[k] = static_cast<std::int32_t>(static_cast<std::uint32_t>(acc[k]) +
                                           std::uint32_t(w * (k + 1)));
      __asm__ volatile("" : "+r"(w));
    }
    macs += std::uint64_t(kInner) * C;
    elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  } while (elapsed < seconds);
  volatile std::int32_t keep = acc[0];
  (void)keep;
  return static_cast<double>(macs) / elapsed;
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "STAR C++ core: weight selector, fixed-point MLP, accelerator emulator";

  m.def("partition_of", &partition_of_batch, py::arg("xyz"), py::arg("P"),
        "Azimuth sector index of each row of xyz (N, 3), metres; the exact integer "
        "arithmetic of star.kinematics.task_space.partition_of.");
  m.attr("INVALID_PARTITION") = star::kInvalidPartition;
  m.def(
      "sector_directions",
      [](std::int32_t P) {
        if (P < 1 || P > (1 << 24)) throw py::value_error("P must be in [1, 2^24]");
        py::array_t<std::int64_t> out({static_cast<py::ssize_t>(P), py::ssize_t{2}});
        auto o = out.mutable_unchecked<2>();
        for (std::int32_t k = 0; k < P; ++k) {
          const auto d = star::sector_direction(k, P);
          o(k, 0) = d.s;
          o(k, 1) = d.c;
        }
        return out;
      },
      py::arg("P"),
      "The selector's sector boundaries (P, 2) int64: (sin, cos)(2 pi k / P) * 2^52 "
      "(star.kinematics.task_space.sector_directions).");
  m.def(
      "inside_radius",
      [](py::array_t<double, py::array::c_style | py::array::forcecast> xyz, double r) {
        if (xyz.ndim() != 2 || xyz.shape(1) != 3) {
          throw py::value_error("xyz must have shape (N, 3)");
        }
        py::array_t<bool> out(xyz.shape(0));
        auto in = xyz.unchecked<2>();
        auto o = out.mutable_unchecked<1>();
        for (py::ssize_t i = 0; i < xyz.shape(0); ++i) {
          o(i) = star::inside_radius(in(i, 0), in(i, 1), r);
        }
        return out;
      },
      py::arg("xyz"), py::arg("r"),
      "x^2 + y^2 < r^2 per row, the inner actors' rule "
      "(star.kinematics.task_space.inside_radius).");

  // ---- fixed point ----------------------------------------------------------
  m.attr("TANH_IN_FRAC") = star::kTanhInFrac;
  m.attr("HIDDEN_FRAC") = star::kHiddenFrac;
  m.attr("MIN_FRAC") = star::kMinFrac;
  m.attr("MAX_FRAC") = star::kMaxFrac;
  m.attr("MAX_BIAS_SHIFT") = star::kMaxBiasShift;
  m.attr("TANH_MAX_ABS_ERROR") = star::kTanhMaxAbsError;
  m.def(
      "tanh_coefficients",
      [] {
        constexpr int rows = star::kTanhDegree + 1, cols = star::kTanhSegments;
        py::array_t<std::int16_t> t({rows, cols});
        std::copy(&star::kTanhCoef[0][0], &star::kTanhCoef[0][0] + rows * cols, t.mutable_data());
        return t;
      },
      "The hardware tanh's coefficients, int16 (5, 16): C_k of segment s at [k, s] (a copy).");
  m.def(
      "tanh_q15",
      [](py::array_t<std::int16_t, py::array::c_style | py::array::forcecast> z) {
        py::array_t<std::int16_t> y(z.request().shape);
        const std::int16_t* zp = z.data();
        std::int16_t* yp = y.mutable_data();
        for (py::ssize_t i = 0; i < z.size(); ++i) yp[i] = star::tanh_q15(zp[i]);
        return y;
      },
      py::arg("z"), "The hardware tanh: int16 Q3.12 in, int16 Q0.15 out, elementwise.");
  m.def(
      "requantize",
      [](py::array_t<std::int64_t, py::array::c_style | py::array::forcecast> acc, int shift) {
        if (shift < -62 || shift > 62) throw py::value_error("shift must lie in [-62, 62]");
        py::array_t<std::int16_t> y(acc.request().shape);
        for (py::ssize_t i = 0; i < acc.size(); ++i)
          y.mutable_data()[i] = star::requantize(acc.data()[i], shift);
        return y;
      },
      py::arg("acc"), py::arg("shift"),
      "sat16(round_shift(acc, shift)), elementwise (fixed_point.hpp).");
  m.def(
      "quantize_input",
      [](FloatArray x, int frac) {
        if (frac < star::kMinFrac || frac > star::kMaxFrac)
          throw py::value_error("frac must lie in [0, 30]");
        py::array_t<std::int16_t> q(x.request().shape);
        // The networks' (vector) path; the scalar one only to name a bad element.
        const auto n = static_cast<std::size_t>(x.size());
        if (star::detail::quantize_floats(x.data(), n, frac, q.mutable_data())) return q;
        std::size_t i = 0;
        std::int16_t unused = 0;
        while (star::quantize_input(x.data()[i], frac, &unused) == star::QuantizeResult::ok) ++i;
        throw py::value_error("input element " + std::to_string(i) + " is not finite (NaN or inf)");
      },
      py::arg("x"), py::arg("frac"), "sat16(floor(x * 2^frac + 0.5)) of float32 x, elementwise.");
  // ---- kernels (star/simd.hpp) ----------------------------------------------
  // STAR_KERNEL names the kernel to run; an unknown or unsupported one stops the import.
  if (!star::kernel_env_error().empty()) throw py::import_error(star::kernel_env_error());
  m.def("simd_kernel", &star::simd_kernel_name,
        "The kernel that runs now (scalar, avx2, avxvnni, avx512, avx512vnni); same as kernel().");
  m.def(
      "kernel", [] { return std::string(star::kernel_name(star::active_kernel())); },
      "The kernel that runs now: the best this CPU supports, or STAR_KERNEL's, or set_kernel's.");
  m.def(
      "kernels",
      [] {
        std::vector<std::string> v;
        for (int i = 0; i < star::kNumKernels; ++i)
          v.emplace_back(star::kernel_name(static_cast<star::Kernel>(i)));
        return v;
      },
      "Every kernel this build carries, slowest first.");
  m.def(
      "kernels_supported",
      [] {
        std::vector<std::string> v;
        for (int i = 0; i < star::kNumKernels; ++i) {
          const auto k = static_cast<star::Kernel>(i);
          if (star::kernel_supported(k)) v.emplace_back(star::kernel_name(k));
        }
        return v;
      },
      "The kernels this CPU runs, slowest first (scalar always).");
  m.def(
      "best_kernel", [] { return std::string(star::kernel_name(star::best_kernel())); },
      "The fastest kernel this CPU runs (the default).");
  m.def(
      "set_kernel",
      [](const std::string& name) {
        star::Kernel k = star::Kernel::scalar;
        if (!star::parse_kernel(name.c_str(), &k)) {
          throw py::value_error("no kernel '" + name + "'; the kernels are " +
                                star::kernel_list(false));
        }
        if (!star::set_kernel(k)) {
          throw py::value_error("this CPU does not run kernel '" + name + "'; it runs " +
                                star::kernel_list(true));
        }
      },
      py::arg("name"),
      "Run kernel `name` from now on (for tests and comparisons; every kernel gives the same "
      "results). ValueError for an unknown kernel or one this CPU does not run.");
  m.def(
      "cpu_features",
      [] {
        const star::CpuFeatures& f = star::cpu_features();
        py::dict d;
        d["avx2"] = f.avx2;
        d["fma"] = f.fma;
        d["avxvnni"] = f.avxvnni;
        d["avx512f"] = f.avx512f;
        d["avx512bw"] = f.avx512bw;
        d["avx512dq"] = f.avx512dq;
        d["avx512vl"] = f.avx512vl;
        d["avx512vnni"] = f.avx512vnni;
        d["os_ymm"] = f.os_ymm;
        d["os_zmm"] = f.os_zmm;
        return d;
      },
      "What CPUID and XGETBV report (os_ymm / os_zmm: the OS saves that register state).");
  m.def(
      "mac_rate_probe", &mac_rate_probe, py::arg("seconds") = 0.2,
      "Peak int16 multiply-adds per second of this CPU with the instruction the int16 kernels use "
      "(int32 wrapping accumulation in registers, no memory traffic): an upper bound for any exact "
      "kernel.");

  // ---- networks -------------------------------------------------------------
  auto fp32 = py::class_<star::Fp32Mlp>(
      m, "Fp32Network", "Float32 MLP: tanh after every layer but the last (linear).");
  fp32.def(py::init([](const py::sequence& layers, const std::string& tag) {
             std::vector<star::Fp32Layer> ls;
             for (std::size_t l = 0; l < py::len(layers); ++l)
               ls.push_back(to_fp32_layer(layers[l], l));
             return star::Fp32Mlp(std::move(ls), tag);
           }),
           py::arg("layers"), py::arg("tag") = "",
           "layers: sequence of (W (out, in), b (out,)) float arrays.");
  common_network_api<star::Fp32Mlp>(fp32);
  fp32.def(
      "layers",
      [](const star::Fp32Mlp& n) {
        py::list out;
        for (int l = 0; l < n.shape().num_layers(); ++l) {
          const star::Fp32Layer L = n.layer(l);
          out.append(py::make_tuple(vector_to_array(L.weight, {L.out, L.in}),
                                    vector_to_array(L.bias, {L.out})));
        }
        return out;
      },
      "Copies of the (W, b) pairs.");
  fp32.def("__repr__", [](const star::Fp32Mlp& n) {
    return "<star._core.Fp32Network " + std::string(py::str(layer_sizes(n.shape()))) + ", " +
           std::to_string(n.param_bytes()) + " bytes, id " + std::to_string(n.id()) + ">";
  });

  auto i16 = py::class_<star::Int16Mlp>(m, "Int16Network",
                                        "int16 fixed-point MLP (docs/fixed_point.md): hidden "
                                        "layers requantised to Q3.12, tanh unit to Q0.15; "
                                        "last layer linear to output_frac.");
  i16.def(py::init([](const py::sequence& layers, const std::vector<int>& weight_frac,
                      const std::vector<int>& bias_frac, int input_frac, int output_frac,
                      const std::string& tag) {
            const std::size_t L = py::len(layers);
            if (weight_frac.size() != L || bias_frac.size() != L) {
              throw py::value_error("weight_frac and bias_frac need one entry per layer (" +
                                    std::to_string(L) + "), got " +
                                    std::to_string(weight_frac.size()) + " and " +
                                    std::to_string(bias_frac.size()));
            }
            std::vector<star::Int16Layer> ls;
            for (std::size_t l = 0; l < L; ++l) {
              auto t = py::reinterpret_borrow<py::sequence>(layers[l]);
              if (py::len(t) != 2)
                throw py::value_error("layer " + std::to_string(l) + " must be a pair (W, b)");
              py::array W, b;
              star::Int16Layer Ly;
              Ly.weight = to_int16_vector(t[0], "layer " + std::to_string(l) + " W", &W);
              Ly.bias = to_int16_vector(t[1], "layer " + std::to_string(l) + " b", &b);
              if (W.ndim() != 2)
                throw py::value_error("layer " + std::to_string(l) +
                                      ": W must be 2-D (out, in), got " + shape_str(W));
              if (b.ndim() != 1 || b.shape(0) != W.shape(0)) {
                throw py::value_error("layer " + std::to_string(l) + ": b must have shape (" +
                                      std::to_string(W.shape(0)) + ",), got " + shape_str(b));
              }
              Ly.out = static_cast<int>(W.shape(0));
              Ly.in = static_cast<int>(W.shape(1));
              Ly.weight_frac = weight_frac[l];
              Ly.bias_frac = bias_frac[l];
              ls.push_back(std::move(Ly));
            }
            return star::Int16Mlp(std::move(ls), input_frac, output_frac, tag);
          }),
          py::arg("layers"), py::arg("weight_frac"), py::arg("bias_frac"), py::arg("input_frac"),
          py::arg("output_frac"), py::arg("tag") = "",
          "layers: sequence of (W (out, in), b (out,)) int16 arrays; fractional bits per layer and "
          "of the "
          "input / output (each in [0, 30]).");
  common_network_api<star::Int16Mlp>(i16);
  i16.def_property_readonly("input_frac", &star::Int16Mlp::input_frac)
      .def_property_readonly("output_frac", &star::Int16Mlp::output_frac)
      .def_property_readonly("weight_frac",
                             [](const star::Int16Mlp& n) {
                               std::vector<int> v;
                               for (int l = 0; l < n.shape().num_layers(); ++l)
                                 v.push_back(n.format(l).weight_frac);
                               return v;
                             })
      .def_property_readonly("bias_frac",
                             [](const star::Int16Mlp& n) {
                               std::vector<int> v;
                               for (int l = 0; l < n.shape().num_layers(); ++l)
                                 v.push_back(n.format(l).bias_frac);
                               return v;
                             })
      .def(
          "formats",
          [](const star::Int16Mlp& n) {
            py::list out;
            for (int l = 0; l < n.shape().num_layers(); ++l) {
              const auto f = n.format(l);
              py::dict d;
              d["in_frac"] = f.in_frac;
              d["weight_frac"] = f.weight_frac;
              d["bias_frac"] = f.bias_frac;
              d["out_frac"] = f.out_frac;
              d["shift"] = f.shift;
              d["bias_shift"] = f.bias_shift;
              out.append(d);
            }
            return out;
          },
          "Per layer: fractional bits of input, weights, bias and output, the accumulator's right "
          "shift and "
          "the bias's left shift.")
      .def(
          "layers",
          [](const star::Int16Mlp& n) {
            py::list out;
            for (int l = 0; l < n.shape().num_layers(); ++l) {
              const star::Int16Layer L = n.layer(l);
              out.append(py::make_tuple(vector_to_array(L.weight, {L.out, L.in}),
                                        vector_to_array(L.bias, {L.out})));
            }
            return out;
          },
          "Copies of the (W, b) int16 pairs.")
      .def(
          "quantize_input",
          [](const star::Int16Mlp& n, const py::object& x_in) {
            FloatArray x = FloatArray::ensure(x_in);
            if (!x) throw py::value_error("input must be convertible to a float32 array");
            const std::size_t rows = rows_of(x, n.input_dim(), "input");
            py::array_t<std::int16_t> q = make_output<std::int16_t>(x, rows, n.input_dim());
            std::size_t bad = 0;
            if (n.quantize_inputs(x.data(), rows, q.mutable_data(), &bad) != star::Status::ok) {
              throw_status(star::Status::non_finite_input, bad);
            }
            return q;
          },
          py::arg("x"),
          "float input -> int16 with input_frac fractional bits (round half up, saturate).")
      .def(
          "forward_q",
          [](const star::Int16Mlp& n, const py::object& x_in) {
            const py::array raw = py::array::ensure(x_in);
            if (!raw || raw.dtype().kind() == 'f' || raw.dtype().kind() == 'c') {
              throw py::value_error("forward_q takes int16 input (use forward for float input)");
            }
            auto x =
                py::array_t<std::int16_t, py::array::c_style | py::array::forcecast>::ensure(raw);
            if (!x) {
              throw py::value_error("forward_q takes int16 input (use forward for float input)");
            }
            const std::size_t rows = rows_of(x, n.input_dim(), "input");
            py::array_t<std::int16_t> y = make_output<std::int16_t>(x, rows, n.output_dim());
            const std::int16_t* xp = x.data();
            std::int16_t* yp = y.mutable_data();
            if (rows * n.shape().macs() > kReleaseGilAboveMacs) {
              py::gil_scoped_release release;
              n.forward_q(xp, rows, yp, thread_workspace());
            } else {
              n.forward_q(xp, rows, yp, thread_workspace());
            }
            return y;
          },
          py::arg("xq"),
          "int16 input (input_frac) -> int16 output (output_frac): the integer network.")
      .def(
          "forward_q_reference",
          [](const star::Int16Mlp& n, const py::object& x_in) {
            const py::array raw = py::array::ensure(x_in);
            if (!raw || raw.dtype().kind() == 'f' || raw.dtype().kind() == 'c' ||
                raw.dtype().kind() == 'O') {
              throw py::value_error("forward_q_reference takes int16 input");
            }
            auto x =
                py::array_t<std::int16_t, py::array::c_style | py::array::forcecast>::ensure(raw);
            if (!x) throw py::value_error("forward_q_reference takes int16 input");
            const std::size_t rows = rows_of(x, n.input_dim(), "input");
            py::array_t<std::int16_t> y = make_output<std::int16_t>(x, rows, n.output_dim());
            n.forward_q_reference(x.data(), rows, y.mutable_data());
            return y;
          },
          py::arg("xq"),
          "forward_q computed by plain scalar loops (the definition the SIMD kernels are tested "
          "against).")
      .def("__repr__", [](const star::Int16Mlp& n) {
        return "<star._core.Int16Network " + std::string(py::str(layer_sizes(n.shape()))) + ", " +
               std::to_string(n.param_bytes()) + " bytes, input Q" +
               std::to_string(15 - n.input_frac()) + "." + std::to_string(n.input_frac()) +
               ", id " + std::to_string(n.id()) + ">";
      });

  // ---- hardware spec --------------------------------------------------------
  py::class_<star::HardwareSpec>(
      m, "HardwareSpec",
      "Accelerator parameters (hardware_spec.hpp). Build from a dict holding every "
      "field exactly once; star.accelerator.load_spec reads the JSON files.")
      .def(py::init(&spec_from_dict), py::arg("fields"), py::arg("name") = "custom")
      .def_static("field_names",
                  [] {
                    std::vector<std::string> v;
                    for (const auto& f : star::HardwareSpec::fields()) v.emplace_back(f.name);
                    return v;
                  })
      .def_static("field_units",
                  [] {
                    py::dict d;
                    for (const auto& f : star::HardwareSpec::fields()) d[f.name] = f.unit;
                    return d;
                  })
      .def_property_readonly("name", [](const star::HardwareSpec& s) { return s.name; })
      .def("to_dict", &spec_dict)
      .def("__getitem__",
           [](const star::HardwareSpec& s, const std::string& k) -> py::object {
             // Convert inside the lambda: the accessor must not outlive the temporary dict.
             if (star::HardwareSpec::find_field(k) == nullptr)
               throw py::key_error("HardwareSpec has no field '" + k + "'");
             return spec_dict(s)[py::str(k)];
           })
      .def("__getattr__",
           [](const star::HardwareSpec& s, const std::string& k) -> py::object {
             if (star::HardwareSpec::find_field(k) == nullptr)
               throw py::attribute_error("HardwareSpec has no field '" + k + "'");
             return spec_dict(s)[py::str(k)];
           })
      .def("__repr__", [](const star::HardwareSpec& s) {
        return "<star._core.HardwareSpec '" + s.name + "': " + std::to_string(s.sram_bytes) +
               " B SRAM>";
      });

  // ---- report ---------------------------------------------------------------
  py::class_<star::Report>(
      m, "Report",
      "Cost of one accelerator call (or the sum of several): counts, time (ns) and energy (pJ) "
      "split into load / compute / activation (+ static).")
      .def(py::init<>())
      .def_readonly("inferences", &star::Report::inferences)
      .def_readonly("loads", &star::Report::loads, "SPI bursts (one per tile)")
      .def_readonly("bytes_loaded", &star::Report::bytes_loaded)
      .def_readonly("macs", &star::Report::macs)
      .def_readonly("activations", &star::Report::activations)
      .def_readonly("sram_reads", &star::Report::sram_reads, "accesses of sram_access_bits")
      .def_readonly("sram_writes", &star::Report::sram_writes, "accesses of sram_access_bits")
      .def_readonly("load_ns", &star::Report::load_ns)
      .def_readonly("compute_ns", &star::Report::compute_ns)
      .def_readonly("activation_ns", &star::Report::activation_ns)
      .def_readonly("load_pj", &star::Report::load_pj)
      .def_readonly("compute_pj", &star::Report::compute_pj)
      .def_readonly("activation_pj", &star::Report::activation_pj)
      .def_readonly("static_pj", &star::Report::static_pj)
      .def_property_readonly("total_ns", &star::Report::total_ns)
      .def_property_readonly("total_pj", &star::Report::total_pj)
      .def("to_dict", &report_dict)
      .def("__add__",
           [](const star::Report& a, const star::Report& b) {
             star::Report r = a;
             r += b;
             return r;
           })
      .def("__repr__", [](const star::Report& r) {
        char buf[320];
        std::snprintf(buf, sizeof buf,
                      "<Report %llu inf, %llu loads, %llu B loaded, %llu MACs; %.1f ns (load %.1f, "
                      "compute %.1f, "
                      "act %.1f); %.1f pJ>",
                      (unsigned long long)r.inferences, (unsigned long long)r.loads,
                      (unsigned long long)r.bytes_loaded, (unsigned long long)r.macs, r.total_ns(),
                      r.load_ns, r.compute_ns, r.activation_ns, r.total_pj());
        return std::string(buf);
      });

  // ---- accelerator ----------------------------------------------------------
  py::class_<star::Accelerator>(
      m, "Accelerator",
      "The emulated accelerator (accelerator.hpp): SRAM residency, SPI loading, MAC and "
      "activation timing, energy; counters accumulate until reset_counters().")
      .def(py::init<star::HardwareSpec>(), py::arg("spec"))
      .def_property_readonly("spec", [](const star::Accelerator& a) { return a.spec(); })
      .def_property_readonly("resident_id", &star::Accelerator::resident_id,
                             "id of the resident network, 0 if none")
      .def_property_readonly("counters", [](const star::Accelerator& a) { return a.counters(); })
      .def("reset_counters", &star::Accelerator::reset_counters)
      .def("evict", &star::Accelerator::evict,
           "Forget the resident network (the next use reloads it).")
      .def(
          "load_cost",
          [](const star::Accelerator& a, std::uint64_t nbytes) {
            if (nbytes > star::kMaxLoadBytes) {
              throw py::value_error("nbytes " + std::to_string(nbytes) +
                                    " is beyond the 2^60 bytes a load may have");
            }
            return a.load_cost(nbytes);
          },
          py::arg("nbytes"), "Cost of moving nbytes over SPI (pure).")
      .def(
          "inference_cost",
          [](const star::Accelerator& a, const star::Fp32Mlp& n) {
            return a.inference_cost(n.shape(), n.precision());
          },
          py::arg("net"), "Cost of one inference with the weights already in SRAM (pure).")
      .def(
          "inference_cost",
          [](const star::Accelerator& a, const star::Int16Mlp& n) {
            return a.inference_cost(n.shape(), n.precision());
          },
          py::arg("net"))
      .def(
          "fits", [](const star::Accelerator& a, const star::Fp32Mlp& n) { return a.fits(n); },
          py::arg("net"))
      .def(
          "fits", [](const star::Accelerator& a, const star::Int16Mlp& n) { return a.fits(n); },
          py::arg("net"))
      .def(
          "is_resident",
          [](const star::Accelerator& a, const star::Fp32Mlp& n) { return a.is_resident(n); },
          py::arg("net"))
      .def(
          "is_resident",
          [](const star::Accelerator& a, const star::Int16Mlp& n) { return a.is_resident(n); },
          py::arg("net"))
      .def("load", &accel_load<star::Fp32Mlp>, py::arg("net"),
           "Make net resident; costs only if it is not. A network larger than the SRAM is not made "
           "resident "
           "(infer streams it). Returns the Report.")
      .def("load", &accel_load<star::Int16Mlp>, py::arg("net"))
      .def("infer", &accel_infer<star::Fp32Mlp>, py::arg("net"), py::arg("x"),
           "Run net on x (in,) or (N, in), loading it first if needed -> (y, Report).")
      .def("infer", &accel_infer<star::Int16Mlp>, py::arg("net"), py::arg("x"))
      .def("account", &accel_account<star::Fp32Mlp>, py::arg("net"), py::arg("n") = 1,
           "Charge n inferences of net (loading if needed) without computing outputs -> Report.")
      .def("account", &accel_account<star::Int16Mlp>, py::arg("net"), py::arg("n") = 1);
}
