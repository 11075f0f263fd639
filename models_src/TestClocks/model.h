/* TestClocks' internal data: nothing beyond its outputs (the counts and times are outputs). */
#include "stateless_model.h"
