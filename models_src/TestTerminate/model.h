/* TestTerminate has no state: its output is a function of time, until the time it ends at. */
#include "stateless_model.h"
