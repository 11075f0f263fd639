/* A plain FMI 3.0 Co-Simulation importer: load the binary (dlopen, or LoadLibrary on Windows),
 * instantiate, initialize, and step with a deterministic input signal, printing every requested
 * Float64 after every step (%.17g, so the numbers read back are the doubles computed). The same
 * source is built for every platform the FMI 3.0 FMUs ship for (tests/interop/test_platforms.py).
 *
 * usage: fmi3_run <binary.so> <instantiationToken> <step size> <steps> <vr:n,vr:n,...> [vr:start,start,... ...]
 *   the comma list: the Float64 variables to print, in order, each with its number of elements n;
 *   each further argument: a Float64 input (an array: one start per element). At step k the j-th
 *   input element, counted over all inputs, is  start + 0.05 max(1, |start|) sin(0.37 k + 1.3 j),
 *   the signal of tests/c/fmi2_raw.py input_signal, so the FMI 2.0 FMU can be driven alike.
 * Exit status: 0 every call returned fmi3OK, 1 one did not (named on stderr), 2 usage or loading.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"
#include "library.h"

#define MAX_VALUES 256

typedef struct {
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3EnterInitializationModeTYPE *enter_initialization;
    fmi3ExitInitializationModeTYPE *exit_initialization;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetFloat64TYPE *get_float64;
    fmi3DoStepTYPE *do_step;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *free_instance;
} Fmi3;

typedef struct {
    fmi3ValueReference vr[MAX_VALUES];
    size_t n_vrs;
    double start[MAX_VALUES];
    size_t n_values;
} Inputs;

static void *symbol(void *library, const char *name) {
    void *f = library_symbol(library, name);
    if (!f) fprintf(stderr, "missing %s: %s\n", name, library_error());
    return f;
}

static int load(const char *path, Fmi3 *f) {
    void *library = library_open(path);
    if (!library) {
        fprintf(stderr, "loading %s: %s\n", path, library_error());
        return 0;
    }
    *(void **)&f->instantiate = symbol(library, "fmi3InstantiateCoSimulation");
    *(void **)&f->enter_initialization = symbol(library, "fmi3EnterInitializationMode");
    *(void **)&f->exit_initialization = symbol(library, "fmi3ExitInitializationMode");
    *(void **)&f->set_float64 = symbol(library, "fmi3SetFloat64");
    *(void **)&f->get_float64 = symbol(library, "fmi3GetFloat64");
    *(void **)&f->do_step = symbol(library, "fmi3DoStep");
    *(void **)&f->terminate = symbol(library, "fmi3Terminate");
    *(void **)&f->free_instance = symbol(library, "fmi3FreeInstance");
    return f->instantiate && f->enter_initialization && f->exit_initialization && f->set_float64 && f->get_float64 &&
           f->do_step && f->terminate && f->free_instance;
}

static void log_message(fmi3InstanceEnvironment environment, fmi3Status status, fmi3String category,
                        fmi3String message) {
    (void)environment;
    fprintf(stderr, "[%d] [%s] %s\n", (int)status, category, message);
}

static int ok(fmi3Status status, const char *what) {
    if (status == fmi3OK) return 1;
    fprintf(stderr, "%s returned %d\n", what, (int)status);
    return 0;
}

/* "vr:start,start,..." appended to the inputs; 0 if it is not that form or too many. */
static int parse_input(const char *text, Inputs *in) {
    char *end;
    unsigned long vr = strtoul(text, &end, 10);
    if (*end != ':' || in->n_vrs >= MAX_VALUES) return 0;
    in->vr[in->n_vrs++] = (fmi3ValueReference)vr;
    do {
        if (in->n_values >= MAX_VALUES) return 0;
        in->start[in->n_values++] = strtod(end + 1, &end);
    } while (*end == ',');
    return *end == '\0';
}

/* "vr:n,vr:n,...": the value references into vr, their element count summed into *n_values. */
static size_t parse_outputs(char *text, fmi3ValueReference *vr, size_t *n_values) {
    size_t n = 0;
    *n_values = 0;
    for (char *item = strtok(text, ","); item && n < MAX_VALUES; item = strtok(NULL, ",")) {
        char *end;
        vr[n++] = (fmi3ValueReference)strtoul(item, &end, 10);
        *n_values += *end == ':' ? strtoul(end + 1, NULL, 10) : 1;
    }
    return *n_values <= MAX_VALUES ? n : 0;
}

static int run(const Fmi3 *f, fmi3Instance c, double h, long steps, const fmi3ValueReference *out_vrs, size_t n_out,
               size_t n_values, const Inputs *in) {
    double values[MAX_VALUES], input[MAX_VALUES], t = 0.0;
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    for (long k = 0; k < steps; k++) {
        for (size_t j = 0; j < in->n_values; j++)
            input[j] = in->start[j] + 0.05 * fmax(1.0, fabs(in->start[j])) * sin(0.37 * (double)k + 1.3 * (double)j);
        if (in->n_vrs && !ok(f->set_float64(c, in->vr, in->n_vrs, input, in->n_values), "fmi3SetFloat64")) return 0;
        if (!ok(f->do_step(c, t, h, fmi3True, &event, &terminate, &early, &last), "fmi3DoStep")) return 0;
        t += h;
        if (!ok(f->get_float64(c, out_vrs, n_out, values, n_values), "fmi3GetFloat64")) return 0;
        for (size_t j = 0; j < n_values; j++) printf(j ? " %.17g" : "%.17g", values[j]);
        printf("\n");
    }
    return 1;
}

int main(int argc, char **argv) {
    Fmi3 f;
    Inputs in = {{0}, 0, {0}, 0};
    fmi3ValueReference out_vrs[MAX_VALUES];
    size_t n_out, n_values;
    fmi3Instance c;
    int passed;
    if (argc < 6) {
        fprintf(stderr, "usage: %s <binary.so> <token> <step size> <steps> <vr:n,...> [vr:start,... ...]\n", argv[0]);
        return 2;
    }
    for (int a = 6; a < argc; a++) {
        if (!parse_input(argv[a], &in)) {
            fprintf(stderr, "bad input argument '%s'\n", argv[a]);
            return 2;
        }
    }
    n_out = parse_outputs(argv[5], out_vrs, &n_values);
    if (!n_out) {
        fprintf(stderr, "bad output list '%s'\n", argv[5]);
        return 2;
    }
    if (!load(argv[1], &f)) return 2;
    c = f.instantiate("fmi3_run", argv[2], "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, log_message,
                      NULL);
    if (!c) {
        fprintf(stderr, "fmi3InstantiateCoSimulation returned NULL\n");
        return 1;
    }
    passed = ok(f.enter_initialization(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode") &&
             ok(f.exit_initialization(c), "fmi3ExitInitializationMode") &&
             run(&f, c, strtod(argv[3], NULL), strtol(argv[4], NULL, 10), out_vrs, n_out, n_values, &in) &&
             ok(f.terminate(c), "fmi3Terminate");
    f.free_instance(c);
    return passed ? 0 : 1;
}
