// A batched forward pass over several threads: the rows are cut into one
// contiguous range per thread, each computed with its own Workspace. A
// network is immutable, so threads share it. int16 results are bit-identical
// to a single-threaded call; fp32 results can differ in the last bits for the
// rows of a range shorter than 4 rows (Eigen there, the block kernel above).
#pragma once

#include <algorithm>
#include <cstddef>
#include <thread>
#include <vector>

#include "star/mlp.hpp"

namespace star {

// Threads forward_parallel uses for `requested` (0: one per hardware thread)
// and n rows: at most one per kMinRowsPerThread rows, at least 1.
inline constexpr std::size_t kMinRowsPerThread = 256;
inline unsigned parallel_threads(unsigned requested, std::size_t n) noexcept {
  unsigned t = requested != 0 ? requested : std::max(1u, std::thread::hardware_concurrency());
  const std::size_t by_rows = std::max<std::size_t>(1, n / kMinRowsPerThread);
  return static_cast<unsigned>(std::min<std::size_t>(t, by_rows));
}

// net.forward over n rows with parallel_threads(threads, n) threads; ws is
// the calling thread's Workspace (the others make their own, so a call with
// more than one thread allocates). On non-finite input returns
// Status::non_finite_input with the first such row in *bad_row. Throws
// std::system_error when a thread cannot start (after joining those that did).
template <class Net>
Status forward_parallel(const Net& net, const float* x, std::size_t n, float* y, unsigned threads,
                        Workspace& ws, std::size_t* bad_row = nullptr) {
  const unsigned t = parallel_threads(threads, n);
  if (t <= 1) return net.forward(x, n, y, ws, bad_row);
  const std::size_t nin = std::size_t(net.input_dim());
  const std::size_t nout = std::size_t(net.output_dim());
  // Ranges cut at multiples of 16 rows, so every range but the last fills whole blocks.
  const std::size_t per = (n / t + 15) / 16 * 16;
  struct Part {
    std::size_t r0 = 0, r1 = 0, bad = 0;
    Status status = Status::ok;
  };
  std::vector<Part> parts(t);
  for (unsigned k = 0; k < t; ++k) {
    parts[k].r0 = std::min(n, k * per);
    parts[k].r1 = (k + 1 == t) ? n : std::min(n, (k + 1) * per);
  }
  auto run = [&](Part& p, Workspace& w) {
    if (p.r1 > p.r0)
      p.status = net.forward(x + p.r0 * nin, p.r1 - p.r0, y + p.r0 * nout, w, &p.bad);
  };
  std::vector<std::thread> pool;
  pool.reserve(t - 1);
  try {
    for (unsigned k = 1; k < t; ++k) {
      pool.emplace_back([&run, &parts, k] {
        Workspace w;
        run(parts[k], w);
      });
    }
  } catch (...) {  // a thread could not start: join those that did, then report
    for (auto& th : pool) th.join();
    throw;
  }
  run(parts[0], ws);
  for (auto& th : pool) th.join();
  for (const Part& p : parts) {
    if (p.status != Status::ok) {
      if (bad_row) *bad_row = p.r0 + p.bad;
      return p.status;
    }
  }
  return Status::ok;
}

}  // namespace star
