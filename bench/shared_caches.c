/* Whether two CPUs of this machine share their first- and second-level caches (two hardware
 * threads of one core, as a VM's "cores" can be), measured: each CPU chases a random cycle of
 * pointers through a buffer of its own, first alone, then both at once. Buffers that fit one
 * cache level alone but not twice over slow down only when the two CPUs share that level.
 * Built and run by bench/shared_caches.sh; see docs/benchmarks.md. */
#define _GNU_SOURCE
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

struct chase {
    int cpu;
    size_t kib;
    long loads;
    double ns_per_load;
    pthread_barrier_t *start;
};

/* Where each chase leaves its last pointer, so that the compiler keeps the loads. */
static volatile uint64_t sink;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static void *run(void *arg) {
    struct chase *c = arg;
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(c->cpu, &set);
    if (pthread_setaffinity_np(pthread_self(), sizeof set, &set) != 0) {
        fprintf(stderr, "cannot run on CPU %d\n", c->cpu);
        exit(2);
    }
    /* One pointer per 64-byte line, the lines visited in a random cycle (xorshift draws). */
    size_t lines = c->kib * 1024 / 64;
    uint64_t *buf = aligned_alloc(64, lines * 64);
    size_t *order = malloc(lines * sizeof *order);
    if (!buf || !order) {
        fprintf(stderr, "out of memory\n");
        exit(2);
    }
    uint64_t x = 0x9e3779b97f4a7c15ull ^ (uint64_t)(c->cpu + 1);
    for (size_t i = 0; i < lines; i++) order[i] = i;
    for (size_t i = lines - 1; i > 0; i--) {
        x ^= x << 13, x ^= x >> 7, x ^= x << 17;
        size_t j = x % (i + 1), t = order[i];
        order[i] = order[j], order[j] = t;
    }
    for (size_t i = 0; i < lines; i++) buf[order[i] * 8] = order[(i + 1) % lines] * 8;
    free(order);
    uint64_t p = 0;
    for (size_t i = 0; i < 4 * lines; i++) p = buf[p]; /* warm */
    if (c->start) pthread_barrier_wait(c->start);
    double t0 = now();
    for (long i = 0; i < c->loads; i++) p = buf[p];
    c->ns_per_load = (now() - t0) * 1e9 / c->loads;
    sink = p;
    free(buf);
    return NULL;
}

static double alone(int cpu, size_t kib, long loads) {
    struct chase c = {cpu, kib, loads, 0.0, NULL};
    run(&c);
    return c.ns_per_load;
}

static void both(int a, int b, size_t kib, long loads, double out[2]) {
    pthread_barrier_t start;
    pthread_barrier_init(&start, NULL, 2);
    struct chase c[2] = {{a, kib, loads, 0.0, &start}, {b, kib, loads, 0.0, &start}};
    pthread_t t[2];
    for (int i = 0; i < 2; i++) pthread_create(&t[i], NULL, run, &c[i]);
    for (int i = 0; i < 2; i++) pthread_join(t[i], NULL);
    out[0] = c[0].ns_per_load, out[1] = c[1].ns_per_load;
}

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: shared_caches CPU_A CPU_B LOADS KIB...\n");
        return 2;
    }
    int a = atoi(argv[1]), b = atoi(argv[2]);
    long loads = atol(argv[3]);
    printf("| buffer per CPU | CPU %d alone (ns per load) | both at once (ns per load) | slower by |\n", a);
    printf("|---:|---:|---:|---:|\n");
    for (int i = 4; i < argc; i++) {
        size_t kib = strtoul(argv[i], NULL, 10);
        double one = alone(a, kib, loads), two[2];
        both(a, b, kib, loads, two);
        double worse = two[0] > two[1] ? two[0] : two[1];
        printf("| %zu KiB | %.2f | %.2f / %.2f | %.2fx |\n", kib, one, two[0], two[1], worse / one);
    }
    return 0;
}
