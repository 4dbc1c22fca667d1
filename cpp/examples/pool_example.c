/* One STAR task on a microcontroller: select the target's actor, one int16 inference,
 * clip to the joint limits. star_pool.h is written by
 *   star export --pool panda-32KiB-fp32-ppo-P128 --header star_pool.h
 * Build: cc -std=c99 -O2 pool_example.c -lm   (libm: the selector's atan2 / hypot only)
 * Usage: pool_example x y z [q_1 ... q_n]   (target in m, current joints in rad) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "star_pool.h"

int main(int argc, char** argv) {
  float x[STAR_INPUT_DIM], q[STAR_OUTPUT_DIM];
  const int n = STAR_OUTPUT_DIM; /* DoF; input = [q_cur, p_cur, p_tar, d] */
  float *q_cur = x, *p_cur = x + n, *p_tar = x + n + 3;
  int i, k;
  if (argc != 4 && argc != 4 + n) return 2;
  for (i = 0; i < 3; ++i) p_tar[i] = (float)atof(argv[1 + i]);
  for (i = 0; i < n; ++i) q_cur[i] = argc > 4 ? (float)atof(argv[4 + i]) : 0.0f;
  /* p_cur: the flange position the arm reports (forward kinematics). The shipped actors
   * read p_tar alone, so here it is set to the target and d to 0. */
  for (i = 0; i < 3; ++i) p_cur[i] = p_tar[i];
  x[n + 6] = 0.0f;
  k = star_select_network(p_tar[0], p_tar[1], p_tar[2]); /* the one network to load */
  if (k < 0 || star_infer_net(k, x, q) != 0) return 1;   /* NaN / inf input */
  star_clip_joints(q);                                   /* the joint limits */
  printf("%d", k);
  for (i = 0; i < n; ++i) printf(" %.9g", q[i]);
  printf("\n");
  /* Closed loop: send q to the servo; if the flange ends farther than 5 mm from p_tar,
   * refill q_cur / p_cur / d from the sensors and infer again (the runtime allows 15). */
  return 0;
}
