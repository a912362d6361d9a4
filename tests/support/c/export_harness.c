/* Test harness for the C that `graspaff export-c` generates (tests/test_export_c.py).

   Built with -DPREFIX=name -DPREFIX_U=NAME -DHEADER="\"name.h\"" against one export; it
   only calls the generated API and writes what it answers, little-endian, to stdout:
     points   every extended point of every network (then the default network again), by
              extended index and then by codes
     frames   each 11-byte record on stdin (id u16, dlc u8, 8 data bytes) through
              handle_frame: a count byte, then per frame id u16, dlc u8, 8 data bytes
     rows     every row of every kind of every network through the generic row_ext
     errors   one line "name value" per refused or edge-case call
     bench_frames REPS  answers per second of handle_frame over the frames on stdin
     bench N  answers per second of stability_ext over N pseudo-random precomputed points */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include HEADER

#define CAT_(a, b) a##_##b
#define CAT(a, b) CAT_(a, b)
#define F(x) CAT(PREFIX, x)
#define M(x) CAT(PREFIX_U, x)

static void put8(unsigned v) { putchar((int)(v & 0xFFu)); }
static void put16(unsigned v) { put8(v); put8(v >> 8); }
static void put32(uint32_t v) { put16(v & 0xFFFFu); put16(v >> 16); }

static void codes_of(uint32_t e, const uint8_t *cards, const uint32_t *strides, unsigned n,
                     uint8_t *codes)
{
    unsigned k, c;
    for (k = 0; k < n; ++k) {
        c = (unsigned)((e / strides[k]) % (cards[k] + 1u));
        codes[k] = (uint8_t)(c == cards[k] ? M(UNKNOWN) : c);
    }
}

static void fail(const char *what, int r)
{
    fprintf(stderr, "%s failed: %d\n", what, r);
    exit(3);
}

static void put_choice(const F(choice) *ch) { put8(ch->action); put8(ch->tie); put16(ch->value); }

static void points(int by_codes)
{
    unsigned n, net, k;
    uint32_t o, a, sup;
    uint16_t stab[M(N_OUTCOMES)], row[M(N_ACTIONS)];
    uint8_t oc[M(N_OBJECT_VARS)], ac[M(N_ACTION_VARS)];
    F(choice) ch;
    int r;
    for (n = 0; n <= M(N_NETWORKS); ++n) {
        net = n < M(N_NETWORKS) ? n : M(NET_DEFAULT);
        for (o = 0; o < M(N_OBJECT_POINTS); ++o) {
            codes_of(o, F(object_cards), F(object_ext_strides), M(N_OBJECT_VARS), oc);
            for (a = 0; a < M(N_ACTION_POINTS); ++a) {
                codes_of(a, F(action_cards), F(action_ext_strides), M(N_ACTION_VARS), ac);
                r = by_codes ? F(stability)(net, oc, ac, stab) : F(stability_ext)(net, o, a, stab);
                if (r) fail("stability", r);
                for (k = 0; k < M(N_OUTCOMES); ++k) put16(stab[k]);
                r = by_codes ? F(support)(net, oc, ac, &sup) : F(support_ext)(net, o, a, &sup);
                if (r) fail("support", r);
                put32(sup);
#if M(HAS_INTERVAL)
                {
                    uint16_t iv[2];
                    r = by_codes ? F(interval)(net, oc, ac, iv) : F(interval_ext)(net, o, a, iv);
                    if (r) fail("interval", r);
                    put16(iv[0]);
                    put16(iv[1]);
                }
                {
                    uint8_t flag = 2u;
                    r = by_codes ? F(misfit)(net, oc, ac, &flag) : F(misfit_ext)(net, o, a, &flag);
                    if (r) fail("misfit", r);
                    put8(flag);
                }
#endif
            }
        }
        for (o = 0; o < M(N_OBJECT_POINTS); ++o) {
            codes_of(o, F(object_cards), F(object_ext_strides), M(N_OBJECT_VARS), oc);
            r = by_codes ? F(pda)(net, oc, row) : F(pda_ext)(net, o, row);
            if (r) fail("pda", r);
            for (k = 0; k < M(N_ACTIONS); ++k) put16(row[k]);
            r = by_codes ? F(pea)(net, oc, row) : F(pea_ext)(net, o, row);
            if (r) fail("pea", r);
            for (k = 0; k < M(N_ACTIONS); ++k) put16(row[k]);
            r = by_codes ? F(best)(net, oc, &ch) : F(best_ext)(net, o, &ch);
            if (r) fail("best", r);
            put_choice(&ch);
            r = by_codes ? F(pea_best)(net, oc, &ch) : F(pea_best_ext)(net, o, &ch);
            if (r) fail("pea_best", r);
            put_choice(&ch);
        }
    }
}

/* every kind through the generic accessor: per network, per kind, per point its row */
static void rows(void)
{
    unsigned net, kind, k, n;
    uint32_t o, a, n_act, row[256];
    int r;
    for (net = 0; net < M(N_NETWORKS); ++net) {
        for (kind = 0; kind < M(N_KINDS); ++kind) {
            n = F(row_len)(kind);
            n_act = F(kind_by_action)(kind) ? M(N_ACTION_POINTS) : 1u;
            if (F(row_ext)(net, kind, 0, 0, row, 256) == M(E_NO_BLOCK)) {
                put32(0xFFFFFFFFu);   /* this network has no block of this kind */
                continue;
            }
            for (o = 0; o < M(N_OBJECT_POINTS); ++o) {
                for (a = 0; a < n_act; ++a) {
                    r = F(row_ext)(net, kind, o, a, row, 256);
                    if (r) fail("row_ext", r);
                    for (k = 0; k < n; ++k) put32(row[k]);
                }
            }
        }
    }
}

static void frames(void)
{
    unsigned char rec[11];
    F(frame) out[M(MAX_FRAMES)];
    int n, k, j;
    while (fread(rec, 1, sizeof rec, stdin) == sizeof rec) {
        n = F(handle_frame)((uint32_t)(rec[0] | rec[1] << 8), rec + 3, rec[2], out, M(MAX_FRAMES));
        if (n < 0) fail("handle_frame", n);
        put8((unsigned)n);
        for (k = 0; k < n; ++k) {
            put16(out[k].id);
            put8(out[k].dlc);
            for (j = 0; j < 8; ++j) put8(out[k].data[j]);
        }
    }
}

static void errors(void)
{
    uint16_t stab[M(N_OUTCOMES)], row[M(N_ACTIONS)];
    uint8_t oc[M(N_OBJECT_VARS)], ac[M(N_ACTION_VARS)], digest[32], data[8] = {0};
    uint32_t e = 0, sup;
    F(frame) out[M(MAX_FRAMES)];
    uint32_t vals[16];
    int r;
    memset(oc, 0, sizeof oc);
    memset(ac, 0, sizeof ac);
    printf("stability_bad_network %d\n", F(stability_ext)(M(N_NETWORKS), 0, 0, stab));
    printf("stability_bad_object %d\n", F(stability_ext)(0, M(N_OBJECT_POINTS), 0, stab));
    printf("stability_bad_action %d\n", F(stability_ext)(0, 0, M(N_ACTION_POINTS), stab));
    printf("support_bad_network %d\n", F(support_ext)(M(N_NETWORKS), 0, 0, &sup));
    printf("pda_bad_object %d\n", F(pda_ext)(0, M(N_OBJECT_POINTS), row));
    printf("pda_bad_network %d\n", F(pda_ext)(254, 0, row));
    oc[M(N_OBJECT_VARS) - 1] = F(object_cards)[M(N_OBJECT_VARS) - 1];
    printf("object_code_at_card %d\n", F(object_index)(oc, &e));
    oc[M(N_OBJECT_VARS) - 1] = 0;
    ac[0] = F(action_cards)[0];
    printf("action_code_at_card %d\n", F(action_index)(ac, &e));
    printf("stability_codes_bad %d\n", F(stability)(0, oc, ac, stab));
    printf("catalog_past_end %d\n", F(catalog_index)(M(N_CATALOG), &e));
    printf("known_action_past_end %d\n", F(known_action_index)(M(N_ACTIONS), &e));
    r = F(known_action_index)(M(N_ACTIONS) - 1, &e);   /* separate: argument order is unspecified */
    printf("known_action_last %d %lu\n", r, (unsigned long)e);
    printf("row_bad_kind %d\n", F(row_ext)(0, M(N_KINDS), 0, 0, vals, 16));
    printf("row_len_bad_kind %u\n", F(row_len)(M(N_KINDS)));
    memcpy(digest, F(schema_sha256), 32);
    printf("schema_matches %d\n", F(schema_matches)(digest));
    digest[31] ^= 1u;
    printf("schema_differs %d\n", F(schema_matches)(digest));
    printf("handle_short_buffer %d\n", F(handle_frame)(M(BASE_ID), data, 8, out, M(MAX_FRAMES) - 1));
    printf("handle_null_out %d\n", F(handle_frame)(M(BASE_ID), data, 8, 0, M(MAX_FRAMES)));
    printf("handle_response_id %d\n", F(handle_frame)(M(BASE_ID) + 0x10, data, 8, out, M(MAX_FRAMES)));
    printf("handle_below_base %d\n", M(BASE_ID) > 0 ? F(handle_frame)(M(BASE_ID) - 1, data, 8, out, M(MAX_FRAMES)) : 0);
    printf("handle_empty_no_data %d\n", F(handle_frame)(M(BASE_ID), 0, 0, out, M(MAX_FRAMES)));
}

static double now(void)
{
#ifdef CLOCK_MONOTONIC
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
#else   /* a bare-metal C library (newlib under an emulator): processor time */
    return (double)clock() / CLOCKS_PER_SEC;
#endif
}

/* answers per second of stability_ext over n points drawn like the Python benchmark's:
   x = (x * 1103515245 + 12345) mod 2^31, object x % N_OBJECT_POINTS, action x % N_ACTION_POINTS */
static void bench(long n, long reps)
{
    uint32_t *obj = malloc(sizeof *obj * (size_t)n), *act = malloc(sizeof *act * (size_t)n);
    uint32_t x = 1u, acc = 0u;
    uint16_t stab[M(N_OUTCOMES)];
    long i, r;
    double t0, t1;
    for (i = 0; i < n; ++i) {
        x = (x * 1103515245u + 12345u) & 0x7FFFFFFFu;
        obj[i] = x % M(N_OBJECT_POINTS);
        x = (x * 1103515245u + 12345u) & 0x7FFFFFFFu;
        act[i] = x % M(N_ACTION_POINTS);
    }
    t0 = now();
    for (r = 0; r < reps; ++r) {
        for (i = 0; i < n; ++i) {
            F(stability_ext)(M(DEFAULT_NETWORK), obj[i], act[i], stab);
            acc += stab[0];
        }
    }
    t1 = now();
    printf("%.6f %ld %lu\n", t1 - t0, n * reps, (unsigned long)acc);
    free(obj);
    free(act);
}

/* answers per second of handle_frame over the frames on stdin (records as for "frames"),
   held in memory, asked reps times; prints seconds, answers and a checksum */
static void bench_frames(long reps)
{
    unsigned char (*recs)[11] = malloc(200000 * sizeof *recs);
    F(frame) out[M(MAX_FRAMES)];
    long n = 0, i, r;
    uint32_t acc = 0u;
    double t0, t1;
    if (recs == 0) fail("malloc", 0);
    while (n < 200000 && fread(recs[n], 1, 11, stdin) == 11) {
        ++n;
    }
    t0 = now();
    for (r = 0; r < reps; ++r) {
        for (i = 0; i < n; ++i) {
            int k = F(handle_frame)((uint32_t)(recs[i][0] | recs[i][1] << 8), recs[i] + 3, recs[i][2],
                                    out, M(MAX_FRAMES));
            acc += (uint32_t)k + out[0].data[2];
        }
    }
    t1 = now();
    printf("%.6f %ld %lu\n", t1 - t0, n * reps, (unsigned long)acc);
    free(recs);
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "points") == 0) {
        points(0);
        points(1);
    } else if (argc >= 2 && strcmp(argv[1], "rows") == 0) {
        rows();
    } else if (argc >= 2 && strcmp(argv[1], "frames") == 0) {
        frames();
    } else if (argc >= 2 && strcmp(argv[1], "errors") == 0) {
        errors();
    } else if (argc >= 3 && strcmp(argv[1], "bench_frames") == 0) {
        bench_frames(atol(argv[2]));
    } else if (argc >= 4 && strcmp(argv[1], "bench") == 0) {
        bench(atol(argv[2]), atol(argv[3]));
    } else {
        fprintf(stderr, "usage: harness points|rows|frames|errors|bench N REPS|bench_frames REPS\n");
        return 2;
    }
    return fflush(stdout) == 0 ? 0 : 1;
}
