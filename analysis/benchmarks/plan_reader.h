/* Reading the plan files that the Python side writes for the C programs (the bare C master,
 * bare_c_master, and the monolithic reference, mrobot_monolithic): whitespace-separated tokens,
 * integers, doubles as hexadecimal floats (float.hex(), so they arrive bit for bit), type names and
 * hex-encoded strings. Any malformed token ends the program with a message naming the file. */
#ifndef PLAN_READER_H
#define PLAN_READER_H

#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PLAN_MAX_TOKEN 4096

typedef struct {
    FILE *f;
    const char *path;
    const char *program; /* for messages */
} PlanReader;

enum { PLAN_REAL = 0, PLAN_INTEGER = 1, PLAN_BOOLEAN = 2 };

static inline void plan_die(const PlanReader *r, const char *fmt, ...) {
    va_list a;
    va_start(a, fmt);
    fprintf(stderr, "%s: %s: ", r->program, r->path);
    vfprintf(stderr, fmt, a);
    fputc('\n', stderr);
    va_end(a);
    exit(2);
}

static inline void *plan_alloc(const PlanReader *r, int64_t n, size_t size) {
    void *x = calloc((size_t)(n > 0 ? n : 1), size);
    if (!x) plan_die(r, "out of memory");
    return x;
}

/* The plan of a command line `PROGRAM PLAN RECORD_OUT`, open for reading as `program`; a usage line
 * and exit status 2 for another command line, as for a plan that cannot be opened. */
static inline void plan_open(PlanReader *r, int argc, char **argv, const char *program) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s PLAN RECORD_OUT\n", argv[0]);
        exit(2);
    }
    r->path = argv[1];
    r->program = program;
    if (!(r->f = fopen(r->path, "r"))) plan_die(r, "cannot open");
}

static inline void plan_token(PlanReader *r, char *out) {
    if (fscanf(r->f, " %4095s", out) != 1) plan_die(r, "unexpected end of the plan");
}

static inline void plan_expect(PlanReader *r, const char *word) {
    char t[PLAN_MAX_TOKEN];
    plan_token(r, t);
    if (strcmp(t, word) != 0) plan_die(r, "expected '%s', found '%s'", word, t);
}

static inline int64_t plan_integer(PlanReader *r) {
    char t[PLAN_MAX_TOKEN], *end;
    long long v;
    plan_token(r, t);
    v = strtoll(t, &end, 10);
    if (*end) plan_die(r, "'%s' is not an integer", t);
    return (int64_t)v;
}

/* A counted section, `SECTION N`: N in *n, and an array of N zeroed elements of `size` bytes for
 * the section's records. */
static inline void *plan_section(PlanReader *r, const char *section, int64_t *n, size_t size) {
    plan_expect(r, section);
    *n = plan_integer(r);
    return plan_alloc(r, *n, size);
}

static inline double plan_real(PlanReader *r) {
    char t[PLAN_MAX_TOKEN], *end;
    double v;
    plan_token(r, t);
    v = strtod(t, &end);
    if (*end) plan_die(r, "'%s' is not a number", t);
    return v;
}

/* A field `KEY VALUE` of the plan's header. */
static inline int64_t plan_integer_field(PlanReader *r, const char *key) {
    plan_expect(r, key);
    return plan_integer(r);
}

static inline double plan_real_field(PlanReader *r, const char *key) {
    plan_expect(r, key);
    return plan_real(r);
}

/* "Real", "Integer" or "Boolean" -> PLAN_REAL, PLAN_INTEGER, PLAN_BOOLEAN */
static inline int plan_type(PlanReader *r) {
    char t[PLAN_MAX_TOKEN];
    plan_token(r, t);
    if (!strcmp(t, "Real")) return PLAN_REAL;
    if (!strcmp(t, "Integer")) return PLAN_INTEGER;
    if (!strcmp(t, "Boolean")) return PLAN_BOOLEAN;
    plan_die(r, "unknown type '%s'", t);
    return -1;
}

/* A string written as hex bytes ("-" for the empty string); out holds PLAN_MAX_TOKEN / 2 + 1. */
static inline void plan_hex_string(PlanReader *r, char *out) {
    char t[PLAN_MAX_TOKEN];
    size_t n;
    plan_token(r, t);
    n = strcmp(t, "-") ? strlen(t) / 2 : 0;
    for (size_t k = 0; k < n; k++) {
        unsigned byte;
        if (sscanf(t + 2 * k, "%2x", &byte) != 1) plan_die(r, "bad hex string '%s'", t);
        out[k] = (char)byte;
    }
    out[n] = '\0';
}

#endif
