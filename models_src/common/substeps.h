/* Fixed-step work inside doStep: how many internal steps a communication step takes, and the one
 * limit on that count that every model shares. */
#ifndef SUBSTEPS_H
#define SUBSTEPS_H

#include <math.h>

#include "fmu_instance.h"

#define MAX_SUBSTEPS 1e7 /* a step needing more is refused: it would hang the importer */

/* The number of internal steps of the Real parameter `vr_period` a step of h needs, ceil(h/period),
 * as a double. The tolerance keeps h = n * period from becoming n + 1 steps through rounding.
 * Returns FMU_DISCARD (refused, nothing changed) with a log line when the count exceeds
 * MAX_SUBSTEPS; the count is checked as a double, so a huge step never overflows a conversion. */
static inline FmuStatus fmu_step_count(const ModelInstance *m, double t, double h, unsigned vr_period, double *count) {
    const double period = m->data.r[vr_period];
    *count = ceil(h / period - 1e-9);
    if (!(*count <= MAX_SUBSTEPS)) {
        fmu_error(m, "%s at t = %.9g s: a step of %g s needs %.3g sub-steps of %s = %g s; take shorter steps",
                  fmu_function(m), t, h, *count, fmu_real_name(vr_period), period);
        return FMU_DISCARD;
    }
    return FMU_OK;
}

/* Equal sub-steps of at most h_int that end exactly on the communication point: at least one, so
 * a step far shorter than h_int (a sliver left by an importer's time arithmetic) is one sub-step
 * of its own length. */
static inline FmuStatus fmu_substeps(const ModelInstance *m, double t, double h, unsigned vr_h_int, long *n) {
    double count;
    if (fmu_step_count(m, t, h, vr_h_int, &count) != FMU_OK) return FMU_DISCARD;
    *n = count < 1.0 ? 1 : (long)count;
    return FMU_OK;
}

#endif
