/* fmi3_arrays.h - optional model hooks for FMI 3 array variables and Configuration Mode.
 *
 * Declared weak and left undefined by models without arrays, so fmi3_wrapper.c tests the function
 * pointer (NULL: no arrays, the scalar path of fmu_common.c as before).  A model with arrays
 * (test_array_ss.c) keeps each Float64 array contiguous, row-major, in its state.
 */
#ifndef FMI3_ARRAYS_H
#define FMI3_ARRAYS_H

#include "fmu_common.h"

/* The storage of Float64 variable vr if it is an array: returns 1 with *p its first element and *n
 * its current number of elements (after the structural parameters), 0 if vr is a scalar, or -1 if
 * the access is refused (writing != 0 in a phase where it may not be set; the model has logged
 * why).  Reading an output computes it first. */
extern int model_array_float64(Instance *inst, unsigned vr, int writing, double **p, size_t *n)
    __attribute__((weak));

/* fmi3EnterConfigurationMode (entering = 1) and fmi3ExitConfigurationMode (entering = 0): the
 * model accepts its structural parameters in between and checks them on exit. */
extern Status model_configuration(Instance *inst, int entering) __attribute__((weak));

#endif
