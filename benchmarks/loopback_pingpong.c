/* Loopback TCP ping-pong, both ends C (fork): the machine's floor for one lockstep round trip
   (benchmarks/bench_bridge.py). Usage: loopback_pingpong N UP_BYTES DOWN_BYTES; prints the median and p99 in us. */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
static int full(int fd, char *b, int n, int rd) {
  int got = 0;
  while (got < n) { int r = rd ? (int)recv(fd, b + got, n - got, 0) : (int)send(fd, b + got, n - got, 0); if (r <= 0) return -1; got += r; }
  return 0;
}
static int cmp(const void *a, const void *b) { double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y); }
int main(int argc, char **argv) {
  int n = argc > 1 ? atoi(argv[1]) : 5000, up = argc > 2 ? atoi(argv[2]) : 440, down = argc > 3 ? atoi(argv[3]) : 56;
  int ls = socket(AF_INET, SOCK_STREAM, 0), one = 1;
  struct sockaddr_in a; memset(&a, 0, sizeof a); a.sin_family = AF_INET; a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bind(ls, (struct sockaddr *)&a, sizeof a); listen(ls, 1);
  socklen_t l = sizeof a; getsockname(ls, (struct sockaddr *)&a, &l);
  char buf[65536]; memset(buf, 1, sizeof buf);
  pid_t pid = fork();
  if (pid == 0) {
    int fd = accept(ls, NULL, NULL); setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    for (int i = 0; i < n; i++) { if (full(fd, buf, up, 1) || full(fd, buf, down, 0)) break; }
    _exit(0);
  }
  int fd = socket(AF_INET, SOCK_STREAM, 0); connect(fd, (struct sockaddr *)&a, sizeof a);
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  double *t = malloc(n * sizeof *t);
  for (int i = 0; i < n; i++) {
    struct timespec t0, t1; clock_gettime(CLOCK_MONOTONIC, &t0);
    full(fd, buf, up, 0); full(fd, buf, down, 1);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    t[i] = (t1.tv_sec - t0.tv_sec) * 1e6 + (t1.tv_nsec - t0.tv_nsec) / 1e3;
  }
  qsort(t, n, sizeof *t, cmp);
  printf("median %.1f p99 %.1f us\n", t[n / 2], t[(int)(n * 0.99)]);
  waitpid(pid, NULL, 0);
  return 0;
}
