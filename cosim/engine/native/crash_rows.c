/* The rows of a run saved when its process dies of a fatal signal; see crash_rows.h. */
#define _GNU_SOURCE /* SA_ONSTACK, syscall */
#include "crash_rows.h"

#include <fcntl.h>
#include <signal.h>
#include <stddef.h>
#include <string.h>
#include <sys/syscall.h>
#include <unistd.h>

static const int FATAL[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
#define N_FATAL (sizeof FATAL / sizeof FATAL[0])

static const CosimCrashRows *volatile armed;
static struct sigaction previous[N_FATAL];
static long handling; /* the thread saving the rows (its tid, set atomically), or 0 */

/* All of `n` bytes at `at` (a write to a regular file may be short); 0, or -1 on an error. */
static int pwrite_all(int fd, const unsigned char *data, int64_t n, int64_t at) {
    while (n > 0) {
        const ssize_t done = pwrite(fd, data, (size_t)n, (off_t)at);
        if (done <= 0) return -1;
        data += done, n -= done, at += done;
    }
    return 0;
}

/* `value` in decimal into `out` (room for 21 characters); returns its length. No printf: not
 * async-signal-safe. */
static int decimal(char *out, int64_t value) {
    char digits[21];
    int n = 0, len = 0;
    uint64_t u = value < 0 ? (uint64_t)0 - (uint64_t)value : (uint64_t)value;
    do digits[n++] = (char)('0' + (int)(u % 10));
    while (u /= 10);
    if (value < 0) out[len++] = '-';
    while (n) out[len++] = digits[--n];
    return len;
}

/* The chunk's rows complete at the crash: the sampler's count, or while groups of instances run on
 * the pool, the rows every group has passed (each group's cursor ahead of the sampler's in the
 * same chunk; a cursor behind it, or of another chunk, is left from an earlier call). */
static int64_t rows_complete(const CosimCrashRows *c) {
    const CosimSampler *S = c->sampler;
    const CosimGroups *G = c->loop ? c->loop->groups : NULL;
    int64_t least = -1;
    for (int64_t g = 0; G && g < G->n_groups; g++) {
        const int64_t *cursor = G->runs[g].cursor + 2 * c->sampler_index;
        const int64_t ahead = cursor[1] - S->filled;
        if (ahead < 0 || cursor[1] > S->capacity || cursor[0] - S->next_tick != ahead * S->interval_ticks)
            return S->filled;
        least = least < 0 || cursor[1] < least ? cursor[1] : least;
    }
    return least < 0 ? S->filled : least;
}

/* The chunk's `filled` rows at their place in the file; returns the rows the file then holds. */
static int64_t write_chunk(const CosimCrashRows *c, int64_t filled) {
    const CosimSampler *S = c->sampler;
    const int64_t first = S->next_tick / S->interval_ticks - S->filled;
    for (int64_t done = 0; done < filled;) {
        const int64_t n = filled - done < c->scratch_rows ? filled - done : c->scratch_rows;
        for (int64_t r = 0; r < n; r++) {
            unsigned char *row = c->scratch + r * c->file_row_bytes;
            const unsigned char *taken = S->rows + (done + r) * S->row_bytes;
            const double t = c->start_time + (double)(first + done + r) * c->row_time; /* as numpy computes it */
            memcpy(row, &t, sizeof t);
            for (int64_t f = 0; f < c->n_fields; f++)
                memcpy(row + c->file_offset[f], taken + c->chunk_offset[f], (size_t)c->field_bytes[f]);
        }
        if (pwrite_all((int)c->fd, c->scratch, n * c->file_row_bytes,
                       c->header_bytes + (first + done) * c->file_row_bytes))
            return first + done;
        done += n;
    }
    return first + filled;
}

/* The header counting `rows`: the 0-row text with the count's digits in place of its "0", the
 * padding after it shorter by as many characters (numpy leaves room for any count). */
static void write_header(const CosimCrashRows *c, int64_t rows) {
    char digits[21];
    const int n = decimal(digits, rows);
    unsigned char *h = c->header;
    const int64_t tail = c->header_bytes - c->count_at - n; /* the text after the count, padding shortened */
    if (tail < 1) return;
    memmove(h + c->count_at + n, h + c->count_at + 1, (size_t)tail);
    memcpy(h + c->count_at, digits, (size_t)n);
    h[c->header_bytes - 1] = '\n';
    pwrite_all((int)c->fd, h, c->header_bytes, 0);
}

static void append(char *out, int *len, const char *text) {
    const size_t n = strlen(text);
    memcpy(out + *len, text, n);
    *len += (int)n;
}

/* crash.json: {"signal": 11, "tick": 2900, "time_bits": <the float64's bits>, "rows": 2901}. */
static void write_marker(const CosimCrashRows *c, int sig, int64_t rows) {
    char text[160];
    int len = 0, fd;
    const int64_t tick = c->state ? c->state->tick : -1;
    const double t = c->start_time + (double)tick * c->dt;
    int64_t bits;
    memcpy(&bits, &t, sizeof bits);
    append(text, &len, "{\"signal\": ");
    len += decimal(text + len, sig);
    append(text, &len, ", \"tick\": ");
    len += decimal(text + len, tick);
    if (c->state) {
        append(text, &len, ", \"time_bits\": ");
        len += decimal(text + len, bits);
    }
    append(text, &len, ", \"rows\": ");
    len += decimal(text + len, rows);
    append(text, &len, "}\n");
    fd = open(c->marker, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0) return;
    pwrite_all(fd, (const unsigned char *)text, len, 0);
    fsync(fd);
    close(fd);
}

/* While groups of instances run on the pool, the loop's state says only that (the call's start
 * tick, COSIM_RUNNING_GROUPS): the crashing thread's group says which op it was in and at which
 * tick, and becomes the state's, for crash.json and for the parent of an isolated run. */
static void name_the_crashing_group(const CosimCrashRows *c) {
    const CosimGroups *G = c->loop ? c->loop->groups : NULL;
    const int64_t thread = cosim_thread_id();
    CosimState *s = (CosimState *)c->state; /* the loop's own state: the run ends here */
    if (!G || !s || s->running_op != COSIM_RUNNING_GROUPS) return;
    for (int64_t g = 0; g < G->n_groups; g++) {
        const CosimGroupRun *R = &G->runs[g];
        if (R->thread != thread) continue;
        s->tick = R->state.tick;
        s->running_group = R->state.running_group;
        s->running_op = R->state.running_op;
        return;
    }
}

static void on_fatal_signal(int sig) {
    const CosimCrashRows *c = armed;
    long saver = 0; /* the thread saving the rows before this signal, if any */
    if (c &&
        !__atomic_compare_exchange_n(&handling, &saver, syscall(SYS_gettid), 0, __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {
        if (saver != syscall(SYS_gettid)) /* two threads crash at once: the first saves, then ends the process */
            for (;;) pause();
        /* else a fault while saving: straight on to the signal's own action */
    } else if (c) {
        int64_t rows = *c->rows_in_file;
        const int64_t filled = c->sampler ? rows_complete(c) : 0;
        name_the_crashing_group(c);
        if (filled > 0) rows = write_chunk(c, filled);
        if (fdatasync((int)c->fd) == 0) write_header(c, rows);
        write_marker(c, sig, rows);
    }
    cosim_crash_disarm();
    raise(sig); /* blocked until this handler returns, then the previous action's (default: death) */
}

int cosim_crash_arm(const CosimCrashRows *target) {
    struct sigaction action;
    if (armed) return -1;
    memset(&action, 0, sizeof action);
    action.sa_handler = on_fatal_signal;
    action.sa_flags = SA_ONSTACK; /* Python's faulthandler gives threads an alternate stack: a stack overflow's too */
    sigemptyset(&action.sa_mask);
    handling = 0;
    armed = target;
    for (size_t k = 0; k < N_FATAL; k++)
        if (sigaction(FATAL[k], &action, &previous[k])) {
            while (k--) sigaction(FATAL[k], &previous[k], NULL);
            armed = NULL;
            return -1;
        }
    return 0;
}

void cosim_crash_disarm(void) {
    if (!armed) return;
    for (size_t k = 0; k < N_FATAL; k++) sigaction(FATAL[k], &previous[k], NULL);
    armed = NULL;
}

/* cosim_crash_layout's table (crash_rows.h), as cosim_struct_layout's. */
#define CRASH_FIELD(f) \
    { "CosimCrashRows", #f, (int64_t)offsetof(CosimCrashRows, f), (int64_t)sizeof(((CosimCrashRows *)0)->f) }
static const CosimFieldLayout CRASH_LAYOUT[] = {
    {"CosimCrashRows", NULL, 0, (int64_t)sizeof(CosimCrashRows)},
    CRASH_FIELD(fd),
    CRASH_FIELD(marker),
    CRASH_FIELD(header),
    CRASH_FIELD(header_bytes),
    CRASH_FIELD(count_at),
    CRASH_FIELD(rows_in_file),
    CRASH_FIELD(sampler),
    CRASH_FIELD(n_fields),
    CRASH_FIELD(chunk_offset),
    CRASH_FIELD(file_offset),
    CRASH_FIELD(field_bytes),
    CRASH_FIELD(file_row_bytes),
    CRASH_FIELD(start_time),
    CRASH_FIELD(row_time),
    CRASH_FIELD(scratch),
    CRASH_FIELD(scratch_rows),
    CRASH_FIELD(state),
    CRASH_FIELD(dt),
    CRASH_FIELD(loop),
    CRASH_FIELD(sampler_index),
};

const CosimFieldLayout *cosim_crash_layout(int64_t *count) {
    *count = (int64_t)(sizeof CRASH_LAYOUT / sizeof CRASH_LAYOUT[0]);
    return CRASH_LAYOUT;
}
