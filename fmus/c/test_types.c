/* test_types.c - a test FMU with a port of every FMI variable type (tests of the master, issue 12).
 *
 * A step counter drives typed outputs; the typed inputs are echoed through direct feedthrough, so a
 * test can check both reading (each type's own fmiGet*) and writing (fmiSet*) against fmpy:
 *
 *   count  = k0 + number of doSteps taken while `enabled`      (Int32, discrete)
 *   k_out  = 2 k_in + count                                     (Int32)
 *   b_out  = !b_in,  flag = count odd                           (Boolean)
 *   label  = tag + s_in + ":" + count                           (String)
 *   mode   = 1 + count mod 3,  e_out = e_in                     (Enumeration: FMI 2 Integer, FMI 3 Int64)
 *   y      = u + k_in + b_in + e_in + gain * count              (Float64)
 *   FMI 3 only: f32_out = 0.5 f32_in + count (Float32); <w>_out = <w>_in + count for w in
 *   Int8, UInt8, Int16, UInt16, UInt32, Int64, UInt64 (wrapping in the type, as C does);
 *   bin_out = the bytes of bin_in followed by one byte count mod 256 (Binary, bin_in at most
 *   BIN_MAX bytes, start 0xCA 0xFE).
 */
#include "fmu_common.h"

#include <stdbool.h>
#include <stdio.h>
#include <string.h>

enum {
    VR_U = 1, VR_K_IN = 2, VR_B_IN = 3, VR_S_IN = 4, VR_E_IN = 5,
    VR_COUNT = 10, VR_K_OUT = 11, VR_B_OUT = 12, VR_FLAG = 13, VR_LABEL = 14, VR_MODE = 15, VR_E_OUT = 16,
    VR_Y = 17, VR_F32_IN = 20, VR_F32_OUT = 21, VR_W_IN = 30, VR_W_OUT = 40, NW = 7,
    VR_K0 = 50, VR_TAG = 51, VR_ENABLED = 52, VR_GAIN = 53, VR_BIN_IN = 60, VR_BIN_OUT = 61
};
#define STR_MAX 64
#define BIN_MAX 64

typedef struct {
    double u, gain;
    int32_t k_in, k0, steps;
    int64_t e_in;
    bool b_in, enabled;
    float f32_in;
    int8_t i8; uint8_t u8; int16_t i16; uint16_t u16; uint32_t u32; int64_t i64; uint64_t u64;
    char s_in[STR_MAX], tag[STR_MAX], label[2 * STR_MAX + 16];
    uint8_t bin_in[BIN_MAX], bin_out[BIN_MAX + 1];
    size_t bin_n;
} TypesState;

size_t model_state_size(void) { return sizeof(TypesState); }
size_t model_cache_size(void) { return 0; }
size_t model_nx(void) { return 0; }

void model_reset(Instance *inst)
{
    TypesState *s = inst->state;
    memset(s, 0, sizeof *s);
    s->e_in = 1;
    s->enabled = true;
    strcpy(s->s_in, "a");
    strcpy(s->tag, "T");
    s->bin_in[0] = 0xCA;
    s->bin_in[1] = 0xFE;
    s->bin_n = 2;
}

static int32_t count(const TypesState *s) { return s->k0 + s->steps; }

Status model_get_float64(Instance *inst, unsigned vr, double *v)
{
    TypesState *s = inst->state;
    switch (vr) {
    case 0: *v = inst->time; return ST_OK;
    case VR_U: *v = s->u; return ST_OK;
    case VR_GAIN: *v = s->gain; return ST_OK;
    case VR_Y: *v = s->u + s->k_in + (s->b_in ? 1 : 0) + (double)s->e_in + s->gain * count(s); return ST_OK;
    default: return fmu_fail(inst, "getFloat64: unknown value reference %u", vr);
    }
}

Status model_set_float64(Instance *inst, unsigned vr, double v)
{
    TypesState *s = inst->state;
    if (vr == VR_U) { s->u = v; return ST_OK; }
    if (vr == VR_GAIN) { s->gain = v; return ST_OK; }
    return fmu_fail(inst, "setFloat64: unknown value reference %u", vr);
}

/* Int32 and (FMI 2) the Integer-coded enumerations */
Status model_get_int32(Instance *inst, unsigned vr, int32_t *v)
{
    TypesState *s = inst->state;
    switch (vr) {
    case VR_K_IN: *v = s->k_in; return ST_OK;
    case VR_K0: *v = s->k0; return ST_OK;
    case VR_COUNT: *v = count(s); return ST_OK;
    case VR_K_OUT: *v = 2 * s->k_in + count(s); return ST_OK;
    case VR_E_IN: case VR_E_OUT: *v = (int32_t)s->e_in; return ST_OK;
    case VR_MODE: *v = 1 + count(s) % 3; return ST_OK;
    default: return fmu_fail(inst, "getInt32: unknown value reference %u", vr);
    }
}

Status model_set_int32(Instance *inst, unsigned vr, int32_t v)
{
    TypesState *s = inst->state;
    if (vr == VR_K_IN) { s->k_in = v; return ST_OK; }
    if (vr == VR_K0) { s->k0 = v; return ST_OK; }
    if (vr == VR_E_IN) { s->e_in = v; return ST_OK; }
    return fmu_fail(inst, "setInt32: unknown value reference %u", vr);
}

Status model_get_typed(Instance *inst, VarType type, unsigned vr, void *value)
{
    TypesState *s = inst->state;
    const int32_t n = count(s);
    switch (type) {
    case VT_BOOL:
        if (vr == VR_B_IN) { *(bool *)value = s->b_in; return ST_OK; }
        if (vr == VR_B_OUT) { *(bool *)value = !s->b_in; return ST_OK; }
        if (vr == VR_FLAG) { *(bool *)value = (n % 2) != 0; return ST_OK; }
        if (vr == VR_ENABLED) { *(bool *)value = s->enabled; return ST_OK; }
        break;
    case VT_STRING:
        if (vr == VR_S_IN) { *(const char **)value = s->s_in; return ST_OK; }
        if (vr == VR_TAG) { *(const char **)value = s->tag; return ST_OK; }
        if (vr == VR_LABEL) {
            snprintf(s->label, sizeof s->label, "%s%s:%d", s->tag, s->s_in, (int)n);
            *(const char **)value = s->label;
            return ST_OK;
        }
        break;
    case VT_INT64:  /* FMI 3 enumerations are read as Int64 */
        if (vr == VR_E_IN || vr == VR_E_OUT) { *(int64_t *)value = s->e_in; return ST_OK; }
        if (vr == VR_MODE) { *(int64_t *)value = 1 + n % 3; return ST_OK; }
        if (vr == VR_W_IN + 5) { *(int64_t *)value = s->i64; return ST_OK; }
        if (vr == VR_W_OUT + 5) { *(int64_t *)value = (int64_t)((uint64_t)s->i64 + (uint64_t)n); return ST_OK; }
        break;
    case VT_FLOAT32:
        if (vr == VR_F32_IN) { *(float *)value = s->f32_in; return ST_OK; }
        if (vr == VR_F32_OUT) { *(float *)value = 0.5f * s->f32_in + (float)n; return ST_OK; }
        break;
    case VT_INT8:
        if (vr == VR_W_IN + 0) { *(int8_t *)value = s->i8; return ST_OK; }
        if (vr == VR_W_OUT + 0) { *(int8_t *)value = (int8_t)(uint8_t)((uint8_t)s->i8 + (uint8_t)n); return ST_OK; }
        break;
    case VT_UINT8:
        if (vr == VR_W_IN + 1) { *(uint8_t *)value = s->u8; return ST_OK; }
        if (vr == VR_W_OUT + 1) { *(uint8_t *)value = (uint8_t)(s->u8 + n); return ST_OK; }
        break;
    case VT_INT16:
        if (vr == VR_W_IN + 2) { *(int16_t *)value = s->i16; return ST_OK; }
        if (vr == VR_W_OUT + 2) { *(int16_t *)value = (int16_t)(uint16_t)((uint16_t)s->i16 + (uint16_t)n); return ST_OK; }
        break;
    case VT_UINT16:
        if (vr == VR_W_IN + 3) { *(uint16_t *)value = s->u16; return ST_OK; }
        if (vr == VR_W_OUT + 3) { *(uint16_t *)value = (uint16_t)(s->u16 + n); return ST_OK; }
        break;
    case VT_UINT32:
        if (vr == VR_W_IN + 4) { *(uint32_t *)value = s->u32; return ST_OK; }
        if (vr == VR_W_OUT + 4) { *(uint32_t *)value = s->u32 + (uint32_t)n; return ST_OK; }
        break;
    case VT_UINT64:
        if (vr == VR_W_IN + 6) { *(uint64_t *)value = s->u64; return ST_OK; }
        if (vr == VR_W_OUT + 6) { *(uint64_t *)value = s->u64 + (uint64_t)n; return ST_OK; }
        break;
    case VT_BINARY: {
        BinaryValue *b = value;
        if (vr == VR_BIN_IN) { b->data = s->bin_in; b->size = s->bin_n; return ST_OK; }
        if (vr == VR_BIN_OUT) {
            memcpy(s->bin_out, s->bin_in, s->bin_n);
            s->bin_out[s->bin_n] = (uint8_t)n;
            b->data = s->bin_out;
            b->size = s->bin_n + 1;
            return ST_OK;
        }
        break;
    }
    default:
        break;
    }
    return fmu_fail(inst, "get: no variable of type %d with value reference %u", (int)type, vr);
}

Status model_set_typed(Instance *inst, VarType type, unsigned vr, const void *value)
{
    TypesState *s = inst->state;
    switch (type) {
    case VT_BOOL:
        if (vr == VR_B_IN) { s->b_in = *(const bool *)value; return ST_OK; }
        if (vr == VR_ENABLED) { s->enabled = *(const bool *)value; return ST_OK; }
        break;
    case VT_STRING: {
        const char *v = *(const char *const *)value;
        char *dst = vr == VR_S_IN ? s->s_in : vr == VR_TAG ? s->tag : NULL;
        if (!dst) break;
        if (!v || strlen(v) >= STR_MAX) return fmu_fail(inst, "setString: value reference %u: NULL or too long", vr);
        strcpy(dst, v);
        return ST_OK;
    }
    case VT_INT64:
        if (vr == VR_E_IN) { s->e_in = *(const int64_t *)value; return ST_OK; }
        if (vr == VR_W_IN + 5) { s->i64 = *(const int64_t *)value; return ST_OK; }
        break;
    case VT_FLOAT32: if (vr == VR_F32_IN) { s->f32_in = *(const float *)value; return ST_OK; } break;
    case VT_INT8: if (vr == VR_W_IN + 0) { s->i8 = *(const int8_t *)value; return ST_OK; } break;
    case VT_UINT8: if (vr == VR_W_IN + 1) { s->u8 = *(const uint8_t *)value; return ST_OK; } break;
    case VT_INT16: if (vr == VR_W_IN + 2) { s->i16 = *(const int16_t *)value; return ST_OK; } break;
    case VT_UINT16: if (vr == VR_W_IN + 3) { s->u16 = *(const uint16_t *)value; return ST_OK; } break;
    case VT_UINT32: if (vr == VR_W_IN + 4) { s->u32 = *(const uint32_t *)value; return ST_OK; } break;
    case VT_UINT64: if (vr == VR_W_IN + 6) { s->u64 = *(const uint64_t *)value; return ST_OK; } break;
    case VT_BINARY: {
        const BinaryValue *b = value;
        if (vr != VR_BIN_IN) break;
        if (b->size > BIN_MAX || (b->size && !b->data))
            return fmu_fail(inst, "setBinary: bin_in takes at most %d bytes, got %zu", BIN_MAX, b->size);
        if (b->size) memcpy(s->bin_in, b->data, b->size);
        s->bin_n = b->size;
        return ST_OK;
    }
    default: break;
    }
    return fmu_fail(inst, "set: no variable of type %d with value reference %u", (int)type, vr);
}

Status model_do_step(Instance *inst, double h)
{
    TypesState *s = inst->state;
    (void)h;
    if (s->enabled) s->steps++;
    return ST_OK;
}

Status model_exit_init(Instance *inst)
{
    (void)inst;  /* nothing derives from the parameters */
    return ST_OK;
}

void model_get_x(Instance *inst, double x[]) { (void)inst; (void)x; }
void model_set_x(Instance *inst, const double x[]) { (void)inst; (void)x; }
void model_get_dx(Instance *inst, double dx[]) { (void)inst; (void)dx; }
void model_get_nominals(double x[]) { (void)x; }
