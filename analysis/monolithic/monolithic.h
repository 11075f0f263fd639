/* One model's equations as a plain part of the monolithic program: no FMI layer in between.
 *
 * model_part.c is compiled once per model, together with that model's own sources (model.c, ...), and
 * with -D renames of the model_* and fmu_* symbols so several models link into one executable.
 * The monolithic program (monolithic.c) sees a model only through this descriptor. An instance is the
 * model's own ModelInstance; its variables are its value arrays, read and written in place. */
#ifndef MONO_H
#define MONO_H

#include <stddef.h>

typedef struct {
    const char *name; /* the model (FMU) name */
    size_t n_real, n_integer, n_boolean, n_string;
    void *(*create)(const char *instance_name); /* values 0, strings "", NULL when out of memory */
    void (*destroy)(void *instance);
    double *(*reals)(void *instance); /* the instance's Real values, indexed by value reference */
    int *(*integers)(void *instance);
    int *(*booleans)(void *instance);
    int (*set_string)(void *instance, unsigned vr, const char *value); /* 0 ok */
    int (*apply_parameters)(void *instance);                           /* the model's own functions: FmuStatus */
    int (*initialize)(void *instance);
    int (*step)(void *instance, double t, double h); /* also advances the instance's time on success */
} MonoModel;

#endif
