// Links star::core from an installed package and prints the weight sector of a
// target straight behind the base (phi = 3 pi / 2: sector 384 of 512).
#include <cstdio>
#include <star/star.hpp>

int main() {
  const int k = star::partition_of(-0.5, 0.0, 0.5, 512);
  std::printf("sector %d of 512\n", k);
  return k == 384 ? 0 : 1;
}
