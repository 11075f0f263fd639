/* TestTypes' internal data: the step counter. Its outputs follow its inputs at once (model_outputs). */
#ifndef MODEL_H
#define MODEL_H

#include <stdint.h>

#define MODEL_HAS_OUTPUTS 1

typedef struct {
    uint64_t n_steps; /* communication steps since initialization */
} ModelData;

#endif
