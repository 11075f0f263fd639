/* TestUnits has no state: its outputs are lines in time and the inputs of its last step. */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    int unused; /* C99 forbids an empty struct */
} ModelData;

#endif
