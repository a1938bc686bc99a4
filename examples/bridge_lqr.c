/* bridge_lqr.c: an LQR controller in C for quadpend's lockstep bridge (protocol version 1, see
 * docs/explanation/bridge-protocol.md). POSIX sockets and the C library only.
 *
 *   quadpend analyze gains lqr_hover --out gains/          # writes gains/lqr_hover.gains.txt
 *   cc -O2 -ffp-contract=off -o bridge_lqr examples/bridge_lqr.c -lm
 *   ./bridge_lqr gains/lqr_hover.gains.txt 127.0.0.1:4570  # listens; quadpend connects
 *   quadpend run scenario.yaml   # with controller: {type: external, address: 127.0.0.1:4570}
 *
 * It computes what quadpend's own LQR computes: u = -K e, where e is the state error x - x_ref
 * turned into the yaw frame of the current heading (yaw error wrapped to (-pi, pi] and limited to
 * +-max_yaw_error_rad), with the modelled motor thrusts appended when the design has the motor lag
 * (n > n_plant), and predicted through the commands still in flight (predict_steps of latency):
 * e <- A e + B u_pending, oldest first. Each command is then queued clipped to the thrust band. All
 * of K, A, B, the band and those settings come from the gain file, so this program holds no model.
 *
 * Options: HOST:PORT (default 127.0.0.1:4570; port 0 picks a free one; the address is printed as
 * "bridge_lqr: listening on HOST:PORT"), --once (serve one simulator, then exit; otherwise each
 * connection is served by a forked child, so a sweep's workers are served at once), --allow-remote
 * (a host other than 127.x.x.x: the bridge has no authentication).
 * -ffp-contract=off keeps the compiler from fusing a*b+c (quadpend's numbers are not fused).
 */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/types.h>
#include <unistd.h>

#define PROTOCOL_VERSION 1
enum { F_HELLO = 1, F_WELCOME, F_RESET, F_MEASUREMENT, F_COMMAND, F_END, F_ERROR };
#define MAXN 64       /* design states */
#define MAXM 16       /* inputs */
#define MAXCH 256     /* channels, states, extras */
#define MAXTEXT 256   /* bytes of one name */
#define MAX_FRAME (1 << 20)
#define IDLE_TIMEOUT_S 3600
#define PI_F64 3.141592653589793 /* the double nearest pi (Python's math.pi) */

typedef struct {
    int n, m, n_plant, L, n_states, sat; /* sat: 0 none, 1 clip, 2 scale */
    double dt, max_yaw;
    char states[MAXN][MAXTEXT];
    double lo[MAXM], hi[MAXM], u0[MAXM];
    double K[MAXM * MAXN], A[MAXN * MAXN], B[MAXN * MAXM];
} Gains;

/* ------------------------------------------------------------------------------ the gain file */

static int read_numbers(char *rest, double *out, int want, const char *key) {
    int got = 0;
    char *save = NULL;
    for (char *tok = strtok_r(rest, " \t\r\n", &save); tok; tok = strtok_r(NULL, " \t\r\n", &save)) {
        if (got >= want) break;
        out[got++] = strtod(tok, NULL);
    }
    if (got != want) {
        fprintf(stderr, "bridge_lqr: gain file: %s has %d numbers, expected %d\n", key, got, want);
        return -1;
    }
    return 0;
}

static int load_gains(const char *path, Gains *g) {
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "bridge_lqr: cannot open %s: %s\n", path, strerror(errno));
        return -1;
    }
    memset(g, 0, sizeof *g);
    char *line = NULL;
    size_t cap = 0;
    int ok = 0, have = 0;
    while (getline(&line, &cap, f) > 0) {
        if (line[0] == '#' || line[0] == '\n') continue;
        char *save = NULL, *key = strtok_r(line, " \t\r\n", &save);
        char *rest = save;
        if (!key) continue;
        if (!strcmp(key, "format")) ok = strstr(rest, "quadpend-gains 1") != NULL;
        else if (!strcmp(key, "ctrl_dt_s")) g->dt = strtod(rest, NULL);
        else if (!strcmp(key, "n")) g->n = atoi(rest);
        else if (!strcmp(key, "m")) g->m = atoi(rest);
        else if (!strcmp(key, "n_plant")) g->n_plant = atoi(rest);
        else if (!strcmp(key, "predict_steps")) g->L = atoi(rest);
        else if (!strcmp(key, "max_yaw_error_rad")) g->max_yaw = strtod(rest, NULL);
        else if (!strcmp(key, "saturation")) g->sat = strstr(rest, "clip") ? 1 : strstr(rest, "scale") ? 2 : 0;
        else if (!strcmp(key, "states")) {
            char *s2 = NULL;
            for (char *t = strtok_r(rest, " \t\r\n", &s2); t && g->n_states < MAXN; t = strtok_r(NULL, " \t\r\n", &s2))
                snprintf(g->states[g->n_states++], MAXTEXT, "%s", t);
        } else {
            if (g->n <= 0 || g->n > MAXN || g->m <= 0 || g->m > MAXM || g->L < 0 || g->L > 10000) continue;
            int r = 0;
            if (!strcmp(key, "u_lower_N")) r = read_numbers(rest, g->lo, g->m, key), have |= 1;
            else if (!strcmp(key, "u_upper_N")) r = read_numbers(rest, g->hi, g->m, key), have |= 2;
            else if (!strcmp(key, "u_initial_N")) r = read_numbers(rest, g->u0, g->m, key), have |= 4;
            else if (!strcmp(key, "K")) r = read_numbers(rest, g->K, g->m * g->n, key), have |= 8;
            else if (!strcmp(key, "A")) r = read_numbers(rest, g->A, g->n * g->n, key), have |= 16;
            else if (!strcmp(key, "B")) r = read_numbers(rest, g->B, g->n * g->m, key), have |= 32;
            if (r) ok = 0;
        }
    }
    free(line);
    fclose(f);
    if (!ok || have != 63 || g->n_plant != g->n_states || g->n_plant > g->n || g->dt <= 0) {
        fprintf(stderr, "bridge_lqr: %s is not a complete quadpend gain file (quadpend analyze gains SCENARIO)\n", path);
        return -1;
    }
    return 0;
}

/* ----------------------------------------------------------------------------- the controller */

typedef struct {
    Gains *g;
    int ny, nx, nu, ne;
    int y_of[MAXN];     /* channel index of each design state */
    int ref_of[MAXN];   /* x_ref index of each design state */
    int pair[4][3];     /* (i, j, sign) of the planar pairs, as design-state indices */
    int alpha;
    double queue[10001][MAXM]; /* ring buffer of pending commands (L of them) */
    int head;
    double f[MAXM];     /* modelled motor thrusts */
} Ctrl;

static int index_of(char names[][MAXTEXT], int count, const char *name) {
    for (int i = 0; i < count; i++)
        if (!strcmp(names[i], name)) return i;
    return -1;
}

static void ctrl_reset(Ctrl *c) {
    const Gains *g = c->g;
    for (int q = 0; q < g->L; q++) memcpy(c->queue[q], g->u0, sizeof(double) * g->m);
    c->head = 0;
    for (int i = 0; i < g->n - g->n_plant; i++) c->f[i] = g->u0[i];
}

static double wrap(double a) {
    double w = remainder(a, 2.0 * PI_F64);
    return w == -PI_F64 ? PI_F64 : w;
}

/* u (m) from the measurement y (ny) and the reference x_ref (nx); x_hat (n_plant) the measured state */
static void ctrl_step(Ctrl *c, const double *y, const double *x_ref, double *u, double *x_hat) {
    const Gains *g = c->g;
    int n = g->n, m = g->m, np = g->n_plant;
    double d[MAXN], e[MAXN], t[MAXN];
    for (int i = 0; i < np; i++) {
        x_hat[i] = y[c->y_of[i]];
        d[i] = x_hat[i] - x_ref[c->ref_of[i]];
    }
    memcpy(e, d, sizeof(double) * np);
    double psi = x_hat[c->alpha], cs = cos(psi), sn = sin(psi);
    for (int p = 0; p < 4; p++) {
        int i = c->pair[p][0], j = c->pair[p][1];
        double sign = c->pair[p][2], a = d[i], b = d[j];
        e[i] = cs * a + sign * sn * b;
        e[j] = -sign * sn * a + cs * b;
    }
    double ea = wrap(e[c->alpha]);
    e[c->alpha] = ea > g->max_yaw ? g->max_yaw : (ea < -g->max_yaw ? -g->max_yaw : ea);
    for (int i = np; i < n; i++) e[i] = c->f[i - np];
    for (int q = 0; q < g->L; q++) { /* predict through the pending commands, oldest first */
        const double *up = c->queue[(c->head + q) % (g->L + 1)];
        for (int i = 0; i < n; i++) {
            double s = 0.0, s2 = 0.0;
            for (int k = 0; k < n; k++) s += g->A[i * n + k] * e[k];
            for (int k = 0; k < m; k++) s2 += g->B[i * m + k] * up[k];
            t[i] = s + s2;
        }
        memcpy(e, t, sizeof(double) * n);
    }
    for (int r = 0; r < m; r++) {
        double s = 0.0;
        for (int k = 0; k < n; k++) s += -g->K[r * n + k] * e[k];
        u[r] = s;
    }
    if (g->sat == 1) {
        for (int r = 0; r < m; r++) u[r] = u[r] < g->lo[r] ? g->lo[r] : (u[r] > g->hi[r] ? g->hi[r] : u[r]);
    } else if (g->sat == 2) {
        double ratio = -INFINITY;
        for (int r = 0; r < m; r++) {
            double a = u[r] / g->hi[r], b = u[r] / g->lo[r];
            double hi = a > b ? a : b;
            if (hi > ratio) ratio = hi;
        }
        if (ratio > 1.0)
            for (int r = 0; r < m; r++) u[r] /= ratio;
    }
    /* queue the command clipped to the band; the oldest is what the plant applies next */
    double applied[MAXM], *slot = c->queue[(c->head + g->L) % (g->L + 1)];
    for (int r = 0; r < m; r++) {
        double v = u[r] > g->lo[r] ? u[r] : g->lo[r];
        slot[r] = v < g->hi[r] ? v : g->hi[r];
    }
    memcpy(applied, c->queue[c->head], sizeof(double) * m);
    c->head = (c->head + 1) % (g->L + 1);
    int nf = n - np;
    if (nf) {
        double fn[MAXM];
        for (int i = 0; i < nf; i++) {
            double s = 0.0, s2 = 0.0;
            for (int k = 0; k < nf; k++) s += g->A[(np + i) * n + np + k] * c->f[k];
            for (int k = 0; k < m; k++) s2 += g->B[(np + i) * m + k] * applied[k];
            fn[i] = s + s2;
        }
        memcpy(c->f, fn, sizeof(double) * nf);
    }
}

/* ------------------------------------------------------------------------------------- frames */

static uint32_t get_u32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static double get_f64(const unsigned char *p) {
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) v = v << 8 | p[i];
    double d;
    memcpy(&d, &v, 8);
    return d;
}
static void put_u32(unsigned char *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_u16(unsigned char *p, uint16_t v) {
    p[0] = (unsigned char)v;
    p[1] = (unsigned char)(v >> 8);
}
static void put_f64(unsigned char *p, double d) {
    uint64_t v;
    memcpy(&v, &d, 8);
    for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static int read_exact(int fd, unsigned char *buf, size_t n) {
    size_t got = 0;
    while (got < n) {
        ssize_t r = recv(fd, buf + got, n - got, 0);
        if (r > 0) got += (size_t)r;
        else if (r < 0 && errno == EINTR) continue;
        else return -1; /* closed, or the idle timeout */
    }
    return 0;
}

static int write_all(int fd, const unsigned char *buf, size_t n) {
    while (n) {
        ssize_t w = send(fd, buf, n, 0);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return -1;
        buf += w;
        n -= (size_t)w;
    }
    return 0;
}

static int send_frame(int fd, int type, const unsigned char *payload, uint32_t n) {
    unsigned char *buf = malloc(8 + (size_t)n);
    if (!buf) return -1;
    put_u32(buf, n);
    put_u16(buf + 4, (uint16_t)type);
    put_u16(buf + 6, PROTOCOL_VERSION);
    if (n) memcpy(buf + 8, payload, n);
    int r = write_all(fd, buf, 8 + (size_t)n);
    free(buf);
    return r;
}

static void send_error(int fd, const char *msg) {
    unsigned char buf[4 + MAXTEXT];
    size_t n = strlen(msg);
    if (n > MAXTEXT) n = MAXTEXT;
    put_u32(buf, (uint32_t)n);
    memcpy(buf + 4, msg, n);
    send_frame(fd, F_ERROR, buf, (uint32_t)(4 + n));
    fprintf(stderr, "bridge_lqr: %s\n", msg);
}

/* the next frame's type and payload (at most `limit` bytes), or -1 */
static int recv_frame(int fd, unsigned char *buf, uint32_t limit, uint32_t *len) {
    unsigned char h[8];
    if (read_exact(fd, h, 8)) return -1;
    uint32_t n = get_u32(h);
    int type = h[4] | h[5] << 8, version = h[6] | h[7] << 8;
    if (version != PROTOCOL_VERSION) {
        send_error(fd, "bridge_lqr speaks protocol version 1 only");
        return -1;
    }
    if (n > limit) {
        send_error(fd, "frame larger than its bound");
        return -1;
    }
    if (n && read_exact(fd, buf, n)) return -1;
    *len = n;
    return type;
}

typedef struct {
    const unsigned char *p;
    uint32_t left;
    int bad;
} Rd;
static const unsigned char *take(Rd *r, uint32_t n) {
    if (r->bad || n > r->left) {
        r->bad = 1;
        return NULL;
    }
    const unsigned char *p = r->p;
    r->p += n;
    r->left -= n;
    return p;
}
static void text(Rd *r, char out[MAXTEXT]) {
    const unsigned char *p = take(r, 4);
    uint32_t n = p ? get_u32(p) : 0;
    const unsigned char *s = (!r->bad && n < MAXTEXT) ? take(r, n) : (r->bad = 1, NULL);
    out[0] = 0;
    if (s) {
        memcpy(out, s, n);
        out[n] = 0;
    }
}

/* ---------------------------------------------------------------------------------- a session */

static char channels[MAXCH][MAXTEXT], xnames[MAXCH][MAXTEXT];

static int serve(int fd, Gains *g) {
    static unsigned char buf[MAX_FRAME];
    static Ctrl c;
    uint32_t len;
    char msg[512], scenario[MAXTEXT];
    int type = recv_frame(fd, buf, MAX_FRAME, &len);
    if (type != F_HELLO) {
        if (type > 0) send_error(fd, "expected HELLO");
        return -1;
    }
    Rd r = {buf, len, 0};
    const unsigned char *cnt = take(&r, 32);
    if (!cnt) return send_error(fd, "short HELLO"), -1;
    uint32_t ny = get_u32(cnt), nx = get_u32(cnt + 4), nu = get_u32(cnt + 8), ne = get_u32(cnt + 12);
    uint32_t n_model = get_u32(cnt + 24);
    if (ny > MAXCH || nx > MAXCH || ne > MAXCH || nu != (uint32_t)g->m || n_model > MAXN)
        return send_error(fd, "HELLO does not fit this controller (inputs differ from the gain file)"), -1;
    const unsigned char *sc = take(&r, 24);
    double dt = sc ? get_f64(sc) : 0;
    double lo[MAXM], hi[MAXM];
    const unsigned char *band = take(&r, 8 * 3 * nu);
    for (uint32_t i = 0; band && i < nu; i++) lo[i] = get_f64(band + 8 * i), hi[i] = get_f64(band + 8 * (nu + i));
    take(&r, 8 * (n_model * n_model + n_model * nu)); /* the design model: this controller has its own */
    text(&r, scenario);
    for (uint32_t i = 0; i < ny; i++) text(&r, channels[i]);
    for (uint32_t i = 0; i < nx; i++) text(&r, xnames[i]);
    if (r.bad) return send_error(fd, "short HELLO"), -1;
    if (fabs(dt - g->dt) > 1e-12 * g->dt) {
        snprintf(msg, sizeof msg, "%s: control period %.17g s, the gain file is for %.17g s", scenario, dt, g->dt);
        return send_error(fd, msg), -1;
    }
    for (int i = 0; i < g->m; i++)
        if (fabs(lo[i] - g->lo[i]) > 1e-9 || fabs(hi[i] - g->hi[i]) > 1e-9) {
            snprintf(msg, sizeof msg, "%s: the thrust band differs from the gain file's", scenario);
            return send_error(fd, msg), -1;
        }
    memset(&c, 0, sizeof c);
    c.g = g, c.ny = (int)ny, c.nx = (int)nx, c.nu = (int)nu, c.ne = (int)ne;
    for (int i = 0; i < g->n_plant; i++) {
        c.y_of[i] = index_of(channels, (int)ny, g->states[i]);
        c.ref_of[i] = index_of(xnames, (int)nx, g->states[i]);
        if (c.y_of[i] < 0 || c.ref_of[i] < 0) {
            snprintf(msg, sizeof msg, "%s: state %s is not measured (bridge_lqr needs full-state sensors)", scenario,
                     g->states[i]);
            return send_error(fd, msg), -1;
        }
    }
    static const char *pairs[4][2] = {{"x", "y"}, {"xdot", "ydot"}, {"r", "s"}, {"rdot", "sdot"}};
    static const int signs[4] = {1, 1, -1, -1};
    for (int p = 0; p < 4; p++) {
        c.pair[p][0] = index_of(c.g->states, g->n_plant, pairs[p][0]);
        c.pair[p][1] = index_of(c.g->states, g->n_plant, pairs[p][1]);
        c.pair[p][2] = signs[p];
        if (c.pair[p][0] < 0 || c.pair[p][1] < 0) return send_error(fd, "the gain file lacks a planar state"), -1;
    }
    c.alpha = index_of(c.g->states, g->n_plant, "alpha");
    if (c.alpha < 0) return send_error(fd, "the gain file lacks alpha"), -1;
    /* WELCOME: flags 1 (COMMANDs carry x_hat), no diagnostics, the name */
    unsigned char w[8 + 4 + 10];
    put_u32(w, 1);
    put_u32(w + 4, 0);
    put_u32(w + 8, 10);
    memcpy(w + 12, "bridge_lqr", 10);
    if (send_frame(fd, F_WELCOME, w, sizeof w)) return -1;
    ctrl_reset(&c);
    uint32_t meas_len = 8 + 8 * (1 + 2 * ny + nx + ne), cmd_len = 8 + 8 * (nu + nx);
    unsigned char out[8 + 8 * (MAXM + MAXCH)];
    double y[MAXCH], xr[MAXCH], u[MAXM], xh[MAXN];
    for (;;) {
        type = recv_frame(fd, buf, meas_len, &len);
        if (type == F_END) return 0;
        if (type == F_RESET && len == 4) {
            ctrl_reset(&c);
            continue;
        }
        if (type != F_MEASUREMENT || len != meas_len) {
            if (type > 0) send_error(fd, "expected RESET, MEASUREMENT or END of its size");
            return -1;
        }
        for (uint32_t i = 0; i < ny; i++) y[i] = get_f64(buf + 16 + 8 * i);
        for (uint32_t i = 0; i < nx; i++) xr[i] = get_f64(buf + 16 + 8 * (2 * ny + i));
        ctrl_step(&c, y, xr, u, xh);
        memcpy(out, buf, 8); /* episode, k: echoed */
        for (uint32_t i = 0; i < nu; i++) put_f64(out + 8 + 8 * i, u[i]);
        for (uint32_t i = 0; i < nx; i++) {
            int k = index_of(c.g->states, g->n_plant, xnames[i]);
            put_f64(out + 8 + 8 * (nu + i), k >= 0 ? xh[k] : NAN);
        }
        if (send_frame(fd, F_COMMAND, out, cmd_len)) return -1;
    }
}

int main(int argc, char **argv) {
    const char *gains_path = NULL, *address = "127.0.0.1:4570";
    int once = 0, allow_remote = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--once")) once = 1;
        else if (!strcmp(argv[i], "--allow-remote")) allow_remote = 1;
        else if (!gains_path) gains_path = argv[i];
        else address = argv[i];
    }
    if (!gains_path) {
        fprintf(stderr, "usage: bridge_lqr GAINS_FILE [HOST:PORT] [--once] [--allow-remote]\n");
        return 2;
    }
    static Gains g;
    if (load_gains(gains_path, &g)) return 2;
    char host[64] = "127.0.0.1";
    const char *colon = strrchr(address, ':');
    int port = atoi(colon ? colon + 1 : address);
    if (colon && colon != address) snprintf(host, sizeof host, "%.*s", (int)(colon - address), address);
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, host, &sa.sin_addr) != 1 || port < 0 || port > 65535) {
        fprintf(stderr, "bridge_lqr: %s is not an IPv4 HOST:PORT\n", address);
        return 2;
    }
    if (!allow_remote && (ntohl(sa.sin_addr.s_addr) >> 24) != 127) {
        fprintf(stderr, "bridge_lqr: %s is not loopback; the bridge has no authentication (--allow-remote)\n", host);
        return 2;
    }
    int ls = socket(AF_INET, SOCK_STREAM, 0), one = 1;
    setsockopt(ls, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (ls < 0 || bind(ls, (struct sockaddr *)&sa, sizeof sa) || listen(ls, 64)) {
        fprintf(stderr, "bridge_lqr: cannot listen on %s: %s\n", address, strerror(errno));
        return 2;
    }
    socklen_t sl = sizeof sa;
    getsockname(ls, (struct sockaddr *)&sa, &sl);
    printf("bridge_lqr: listening on %s:%d\n", host, ntohs(sa.sin_port));
    fflush(stdout);
    signal(SIGCHLD, SIG_IGN); /* children are reaped by the system */
    signal(SIGPIPE, SIG_IGN); /* a simulator that went away is a failed send, not a signal */
    for (;;) {
        int fd = accept(ls, NULL, NULL);
        if (fd < 0) {
            if (errno == EINTR) continue;
            return 1;
        }
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        struct timeval tv = {IDLE_TIMEOUT_S, 0};
        setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
        if (once) {
            int r = serve(fd, &g);
            close(fd);
            return r ? 1 : 0;
        }
        pid_t pid = fork();
        if (pid == 0) {
            close(ls);
            int r = serve(fd, &g);
            close(fd);
            _exit(r ? 1 : 0);
        }
        close(fd);
    }
}
