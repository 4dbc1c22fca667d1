// Selector unit tests (CHECK: cpp/tests/check.hpp).
#include <cmath>
#include <cstdio>
#include <limits>

#include "check.hpp"
#include "star/star.hpp"

static void test_selector() {
  CHECK(star::partition_of(0, 0, 0, 8) == 0);
  CHECK(star::partition_of(0, 1, 0, 4) == 0);        // phi = 0 along +y
  CHECK(star::partition_of(1, 0, 0, 4) == 1);        // phi = pi/2 along +x
  CHECK(star::partition_of(0, -1, 0, 4) == 2);       // phi = pi
  CHECK(star::partition_of(-1, 0, 0, 4) == 3);       // phi = 3pi/2
  CHECK(star::partition_of(-1e-300, 1, 0, 4) == 0);  // 2pi - 1e-300 rounds to 2pi: folds to 0
  CHECK(star::partition_of(1, 1, 1, 1) == 0);
  CHECK(star::partition_of(1, 1, 1, 0) == star::kInvalidPartition);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  CHECK(star::partition_of(nan, 0, 0, 8) == star::kInvalidPartition);
  CHECK(star::partition_of(0, inf, 0, 8) == star::kInvalidPartition);
  for (int P : {1, 2, 3, 7, 128, 512, 1 << 20}) {
    for (int i = 0; i < 1000; ++i) {
      const double a = i * 0.0062831;
      const int k = star::partition_of(std::sin(a), std::cos(a), 0.3, P);
      CHECK(k >= 0 && k < P);
    }
  }
}

int main() {
  test_selector();
  return star_test::check_summary("star_selector_tests");
}
