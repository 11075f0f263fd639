/* TestSignal has no state: its outputs are a function of time and the parameters. */
#include "stateless_model.h"
