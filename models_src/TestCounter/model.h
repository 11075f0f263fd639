/* TestCounter's internal data: the integrator state and the step counter. */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    double x;     /* integrator state */
    long n_steps; /* doStep calls since initialization */
} ModelData;

#endif
