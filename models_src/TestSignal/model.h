/* TestSignal has no state: its outputs are a function of time and the parameters. */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    int unused; /* C99 forbids an empty struct */
} ModelData;

#endif
