/*
 * A joint-centring posture task written in C against priostack_abi.h only:
 * the proof that a lab can write a plugin without Rust.
 *
 * Reference form, one row per joint: J = I, reference = -gain * (q - q_mid),
 * where q_mid is the middle of each joint's range (0 for unbounded joints).
 * Params (from the task's `params` table, read through the host's param_f64
 * service): gain (1/s, required), weight (activation of every row, default 1).
 *
 * Build: cc -shared -fPIC -O2 -I ../../core/abi/include -o libposture_c.so posture.c -lm
 *
 * The macros below exist so the test suite can build deliberately broken
 * variants of this plugin (another ABI major, a wrong layout hash, a truncated
 * table) and check that the host refuses them before calling any function.
 */
#include "priostack_plugin.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef POSTURE_ABI_MAJOR
#define POSTURE_ABI_MAJOR PS_ABI_MAJOR
#endif
#ifndef POSTURE_LAYOUT_HASH
#define POSTURE_LAYOUT_HASH PS_LAYOUT_HASH
#endif
#ifndef POSTURE_TABLE_SIZE
#define POSTURE_TABLE_SIZE sizeof(PsPluginTable)
#endif

typedef struct {
    uint32_t dof;
    double gain;
    double weight;
    double *mid;
} Posture;

/* Optional marker so tests can prove a refused plugin never ran: built with
 * -DPOSTURE_MARKER_FILE='"path"', create() appends a line to that file. */
static void mark_called(const char *what) {
#ifdef POSTURE_MARKER_FILE
    FILE *f = fopen(POSTURE_MARKER_FILE, "a");
    if (f) {
        fprintf(f, "%s\n", what);
        fclose(f);
    }
#else
    (void)what;
#endif
}

static PsStatus posture_create(const PsCreateInfo *info, PsTaskShape *shape, void **instance, PsErrorBuf err) {
    mark_called("create");
    if (info->struct_size < sizeof(PsCreateInfo)) {
        ps_set_error(err, "posture_c: host PsCreateInfo too small");
        return PS_ERR;
    }
    double gain = 0.0, weight = 1.0;
    if (info->param_f64 == NULL || info->param_f64(info->params, ps_str("gain"), &gain) != PS_OK) {
        ps_set_error(err, "posture_c: params need a number `gain`");
        return PS_ERR_PARAMS;
    }
    if (!isfinite(gain) || gain <= 0.0) {
        ps_set_error(err, "posture_c: `gain` must be finite and > 0");
        return PS_ERR_PARAMS;
    }
    if (info->param_f64(info->params, ps_str("weight"), &weight) == PS_OK && !(weight >= 0.0 && weight <= 1.0)) {
        ps_set_error(err, "posture_c: `weight` must be in [0, 1]");
        return PS_ERR_PARAMS;
    }
    Posture *p = calloc(1, sizeof *p);
    if (p == NULL) return PS_ERR;
    p->dof = info->dof;
    p->gain = gain;
    p->weight = weight;
    p->mid = calloc(info->dof ? info->dof : 1, sizeof(double));
    if (p->mid == NULL) {
        free(p);
        return PS_ERR;
    }
    for (uint32_t i = 0; i < info->dof; i++) {
        double lo = info->q_min.ptr[i], hi = info->q_max.ptr[i];
        p->mid[i] = (isfinite(lo) && isfinite(hi)) ? 0.5 * (lo + hi) : 0.0;
    }
    shape->max_rows = info->dof;
    shape->form = PS_FORM_REFERENCE;
    *instance = p;
    return PS_OK;
}

static PsStatus posture_update(void *instance, const PsContext *ctx, PsTaskOutput *out, PsErrorBuf err) {
    Posture *p = (Posture *)instance;
    if (ctx->q.len != p->dof) {
        ps_set_error(err, "posture_c: q has the wrong length");
        return PS_ERR_INPUT;
    }
    double e2 = 0.0;
    for (uint32_t r = 0; r < p->dof; r++) {
        for (uint32_t c = 0; c < p->dof; c++) {
            out->jacobian.ptr[r * out->jacobian.row_stride + c * out->jacobian.col_stride] = (r == c) ? 1.0 : 0.0;
        }
        double e = ctx->q.ptr[r] - p->mid[r];
        e2 += e * e;
        out->reference.ptr[r] = -p->gain * e;
        out->activation.ptr[r] = p->weight;
    }
    out->rows = p->dof;
    out->residual = sqrt(e2);
    return PS_OK;
}

static void posture_destroy(void *instance) {
    Posture *p = (Posture *)instance;
    if (p == NULL) return;
    free(p->mid);
    free(p);
}

PRIOSTACK_EXPORT const PsPluginTable priostack_plugin = {
    POSTURE_ABI_MAJOR,
    PS_ABI_MINOR,
    POSTURE_TABLE_SIZE,
    POSTURE_LAYOUT_HASH,
    {(const uint8_t *)"posture_c", 9},
    {(const uint8_t *)"0.1.0", 5},
    posture_create,
    posture_update,
    NULL,
    posture_destroy,
};
