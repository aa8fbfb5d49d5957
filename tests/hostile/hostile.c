/* Hostile task plugins, written against the C headers alone the way a
 * stranger's buggy plugin would be: each build (-DHOSTILE_<FAULT>) is a
 * well-formed one-row task that misbehaves from its `after`-th update on
 * (params: after, default 100). The library name says which fault it is;
 * core/engine/tests/contained.rs and core/cli/tests/e2e.rs load them.
 *
 *   HOSTILE_ABORT      abort() in update
 *   HOSTILE_SEGV       writes through a NULL pointer in update
 *   HOSTILE_HANG       an infinite loop in update
 *   HOSTILE_SLOW       sleeps 5 ms in every update
 *   HOSTILE_EXIT       exit(3) in update
 *   HOSTILE_HUGE_SHAPE reports max_rows = 2^32 - 1 at create
 *   HOSTILE_OVERFLOW   writes 3 values past its Jacobian and reference
 *   HOSTILE_LEAK       leaks (and touches) 1 MiB in every update
 *   HOSTILE_WRITE_LENT writes into q, qd, a frame and the input bytes it was lent
 *   HOSTILE_ERROR      returns an error with its own message
 *   HOSTILE_NAN        a NaN reference
 */
#define _POSIX_C_SOURCE 200809L
#include "priostack_plugin.h"

#include <signal.h>
#include <stdint.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

#if defined(HOSTILE_ABORT)
#define NAME "hostile_abort"
#elif defined(HOSTILE_SEGV)
#define NAME "hostile_segv"
#elif defined(HOSTILE_HANG)
#define NAME "hostile_hang"
#elif defined(HOSTILE_SLOW)
#define NAME "hostile_slow"
#elif defined(HOSTILE_EXIT)
#define NAME "hostile_exit"
#elif defined(HOSTILE_HUGE_SHAPE)
#define NAME "hostile_huge_shape"
#elif defined(HOSTILE_OVERFLOW)
#define NAME "hostile_overflow"
#elif defined(HOSTILE_LEAK)
#define NAME "hostile_leak"
#elif defined(HOSTILE_WRITE_LENT)
#define NAME "hostile_write_lent"
#elif defined(HOSTILE_ERROR)
#define NAME "hostile_error"
#elif defined(HOSTILE_NAN)
#define NAME "hostile_nan"
#else
#error "build with one -DHOSTILE_<FAULT>"
#endif

typedef struct {
    uint32_t dof;
    uint64_t updates;
    uint64_t after;
    void *leaked; /* the leak's chain: reachable, so no compiler removes it */
} Hostile;

static PsStatus hostile_create(const PsCreateInfo *info, PsTaskShape *shape, void **instance, PsErrorBuf err) {
    double after = 100.0;
    if (info->param_f64 != NULL) info->param_f64(info->params, ps_str("after"), &after);
    Hostile *h = calloc(1, sizeof *h);
    if (h == NULL) {
        ps_set_error(err, NAME ": out of memory");
        return PS_ERR;
    }
    h->dof = info->dof;
    h->after = after < 0.0 ? 0 : (uint64_t)after;
#if defined(HOSTILE_HUGE_SHAPE)
    shape->max_rows = UINT32_MAX;
#else
    shape->max_rows = 1;
#endif
    shape->form = PS_FORM_REFERENCE;
    *instance = h;
    return PS_OK;
}

static void misbehave(Hostile *h, const PsContext *ctx, PsTaskOutput *out, PsErrorBuf err, PsStatus *status) {
    (void)h;
    (void)ctx;
    (void)out;
    (void)err;
    (void)status;
#if defined(HOSTILE_ABORT)
    abort();
#elif defined(HOSTILE_SEGV)
    volatile double *nowhere = NULL;
    *nowhere = 1.0;
#elif defined(HOSTILE_HANG)
    for (volatile uint64_t spin = 0;; spin++) {
    }
#elif defined(HOSTILE_SLOW)
    struct timespec ts = {0, 5 * 1000 * 1000};
    nanosleep(&ts, NULL);
#elif defined(HOSTILE_EXIT)
    exit(3);
#elif defined(HOSTILE_OVERFLOW)
    for (size_t k = 0; k < 3; k++) {
        out->jacobian.ptr[h->dof + k] = 42.0;
        out->reference.ptr[1 + k] = 42.0;
    }
#elif defined(HOSTILE_LEAK)
    char *block = malloc(1 << 20);
    if (block != NULL) {
        for (size_t k = 0; k < (1u << 20); k += 4096) block[k] = 1;
        *(void **)block = h->leaked;
        h->leaked = block;
    }
#elif defined(HOSTILE_WRITE_LENT)
    /* The pointers are const in the ABI; a stranger casts that away. */
    ((double *)ctx->q.ptr)[0] += 1.0;
    ((double *)ctx->qd.ptr)[0] += 3.0;
    if (ctx->links > 1) ((PsFrame *)ctx->frames)[1].position[2] += 0.5;
    for (size_t i = 0; i < ctx->n_inputs; i++) {
        if (ctx->inputs[i].bytes.len > 0) ((uint8_t *)ctx->inputs[i].bytes.ptr)[0] ^= 0xff;
    }
#elif defined(HOSTILE_ERROR)
    ps_set_error(err, NAME ": the sensor it needs is not calibrated");
    *status = PS_ERR;
#elif defined(HOSTILE_NAN)
    out->reference.ptr[0] = 0.0 / 0.0;
#endif
}

static PsStatus hostile_update(void *instance, const PsContext *ctx, PsTaskOutput *out, PsErrorBuf err) {
    Hostile *h = instance;
    PsStatus status = PS_OK;
    /* A well-formed row first: joint 0 held where it is. */
    for (uint32_t c = 0; c < h->dof; c++) out->jacobian.ptr[c] = c == 0 ? 1.0 : 0.0;
    out->reference.ptr[0] = 0.0;
    out->activation.ptr[0] = 1.0;
    out->rows = 1;
    if (h->updates++ >= h->after) misbehave(h, ctx, out, err, &status);
    return status;
}

static void hostile_destroy(void *instance) { free(instance); }

PRIOSTACK_EXPORT const PsPluginTable priostack_plugin = {
    PS_ABI_MAJOR, PS_ABI_MINOR, sizeof(PsPluginTable), PS_LAYOUT_HASH,
    {(const uint8_t *)NAME, sizeof(NAME) - 1},
    {(const uint8_t *)"0.1.0", 5},
    hostile_create, hostile_update, NULL, hostile_destroy,
};
