/* The ModelData of a model without state (model.h includes this): its outputs are functions of
 * time, the parameters and the inputs. */
#ifndef STATELESS_MODEL_H
#define STATELESS_MODEL_H

typedef struct {
    int unused; /* C99 forbids an empty struct */
} ModelData;

#endif
