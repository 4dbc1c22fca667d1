/* One STAR task on a microcontroller, as star.PoolPolicy(pool, "int16").predict computes it:
 * the paper's Eq. (2) state from the target and the arm's current joints (p_cur by the
 * header's forward kinematics), the target's actor (the weight selector), one int16
 * inference, the joint limits. star_pool.h is written by
 *   star export --pool panda-32KiB-fp32-ppo-P128 --header star_pool.h
 * (any pool; `star example c --pool NAME` writes this file and that header).
 * Build: cc -std=c99 -O2 pool_example.c -o pool_example -lm   (libm: selector, kinematics)
 * Usage: pool_example x y z q_1 ... q_n    one task: the target (m), the joints (rad)
 *        pool_example < tasks.txt          one task per line, the same numbers
 * Prints one line per task: the network, the n joints to command (rad) and the distance
 * (m) from the target at which the kinematics put the end effector for them. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "star_pool.h"

enum { N = STAR_OUTPUT_DIM, TASK = 3 + STAR_OUTPUT_DIM }; /* DoF; numbers in a task */

/* The actor's input [q_cur, p_cur, p_tar, d] as star.learning.envs.observation builds it:
 * p_cur = FK(q_cur), d = |p_cur - p_tar|, in double, then rounded to float. */
static void state(const double* q_cur, const double* p_tar, float* x) {
  double p_cur[3], d2 = 0.0;
  int i;
  star_fk(q_cur, p_cur);
  for (i = 0; i < N; ++i) x[i] = (float)q_cur[i];
  for (i = 0; i < 3; ++i) {
    const double e = p_cur[i] - p_tar[i];
    x[N + i] = (float)p_cur[i];
    x[N + 3 + i] = (float)p_tar[i];
    d2 += e * e;
  }
  x[N + 6] = (float)sqrt(d2);
}

/* One task, in = [x, y, z, q_1 ... q_n]: prints the network, the joints, the distance.
 * 0, or -1 for a NaN / inf number. */
static int task(const double* in) {
  const int k = star_select_network(in[0], in[1], in[2]); /* the one network to load */
  float x[STAR_INPUT_DIM], q[N];
  double q_cmd[N], p[3], d2 = 0.0;
  int i;
  state(in + 3, in, x);
  if (k < 0 || star_infer_net(k, x, q) != 0) return -1;
  star_clip_joints(q); /* the joint limits */
  for (i = 0; i < N; ++i) q_cmd[i] = q[i];
  star_fk(q_cmd, p); /* where the arm ends if the servo reaches q */
  for (i = 0; i < 3; ++i) d2 += (p[i] - in[i]) * (p[i] - in[i]);
  printf("%d", k);
  for (i = 0; i < N; ++i) printf(" %.9g", q[i]);
  printf(" %.9g\n", sqrt(d2));
  /* Closed loop (PoolPolicy.reach): send q to the servo; while the end effector ends
   * farther than 5 mm from the target, read the joints again and run the task from
   * them (the runtime allows 15 inferences). */
  return 0;
}

/* The TASK numbers of s (space separated, nothing else): 1, else 0. */
static int parse(const char* s, double* in) {
  char* end;
  int i;
  for (i = 0; i < TASK; ++i, s = end) {
    in[i] = strtod(s, &end);
    if (end == s) return 0;
  }
  while (*s == ' ' || *s == '\t' || *s == '\r' || *s == '\n') ++s;
  return *s == '\0';
}

int main(int argc, char** argv) {
  double in[TASK];
  char line[4096], *end;
  long n = 0;
  int i, ok = argc == 1 + TASK;
  if (argc > 1) { /* one task from the arguments */
    for (i = 0; ok && i < TASK; ++i) {
      in[i] = strtod(argv[1 + i], &end);
      ok = end != argv[1 + i] && *end == '\0';
    }
    if (!ok) {
      fprintf(stderr, "usage: %s x y z q_1 ... q_%d   (or one task a line on stdin)\n", argv[0], N);
      return 2;
    }
    return task(in) == 0 ? 0 : 1;
  }
  while (fgets(line, sizeof line, stdin) != NULL) { /* one task a line */
    ++n;
    if (!parse(line, in)) {
      fprintf(stderr, "line %ld: want %d numbers: x y z q_1 ... q_%d\n", n, TASK, N);
      return 2;
    }
    if (task(in) != 0) {
      fprintf(stderr, "line %ld: a number is NaN or inf\n", n);
      return 1;
    }
  }
  return 0;
}
