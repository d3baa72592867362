/* The machine's 1 kHz floor: a minimal loop sleeping to absolute CLOCK_MONOTONIC deadlines
 * 1 ms apart; prints, as one JSON line, how late each wake-up was (p50/p99/max, s) and the
 * period jitter |period - 1 ms| of consecutive wake-ups.
 * Usage: floor SECONDS */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double pct(double *v, long n, double p) { return v[(long)(p * (n - 1))]; }

int main(int argc, char **argv) {
  long n = (long)(1000.0 * (argc > 1 ? atof(argv[1]) : 10.0));
  double *late = malloc(n * sizeof *late), *jit = malloc(n * sizeof *jit), prev = 0;
  struct timespec next, now;
  clock_gettime(CLOCK_MONOTONIC, &next);
  for (long i = 0; i < n; i++) {
    next.tv_nsec += 1000000;
    if (next.tv_nsec >= 1000000000) { next.tv_nsec -= 1000000000; next.tv_sec++; }
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
    clock_gettime(CLOCK_MONOTONIC, &now);
    double t = now.tv_sec + 1e-9 * now.tv_nsec;
    late[i] = (now.tv_sec - next.tv_sec) + 1e-9 * (now.tv_nsec - next.tv_nsec);
    jit[i] = i ? (t - prev - 1e-3 < 0 ? 1e-3 - (t - prev) : t - prev - 1e-3) : 0;
    prev = t;
  }
  qsort(late, n, sizeof *late, cmp);
  qsort(jit + 1, n - 1, sizeof *jit, cmp);
  printf("{\"ticks\": %ld, \"late_p50_s\": %.9f, \"late_p99_s\": %.9f, \"late_max_s\": %.9f, "
         "\"jitter_p50_s\": %.9f, \"jitter_p99_s\": %.9f, \"jitter_max_s\": %.9f}\n",
         n, pct(late, n, .5), pct(late, n, .99), late[n - 1], pct(jit + 1, n - 1, .5),
         pct(jit + 1, n - 1, .99), jit[n - 1]);
  return 0;
}
