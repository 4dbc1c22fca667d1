// The C++ tests' one helper, no framework: a failed CHECK prints its place and
// condition and is counted; a test's main returns check_summary(name).
#pragma once

#include <cstdio>

namespace star_test {
inline int failures = 0;
inline int checks = 0;

inline int check_summary(const char* name) {
  if (failures == 0) {
    std::printf("%s: all %d checks passed\n", name, checks);
  } else {
    std::printf("%s: %d of %d checks FAILED\n", name, failures, checks);
  }
  return failures == 0 ? 0 : 1;
}
}  // namespace star_test

#define CHECK(cond)                                               \
  do {                                                            \
    ++star_test::checks;                                          \
    if (!(cond)) {                                                \
      std::printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond); \
      ++star_test::failures;                                      \
    }                                                             \
  } while (0)
