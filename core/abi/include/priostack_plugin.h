/* priostack plugin helpers for C and C++ task plugins: the ABI
 * (priostack_abi.h, generated from core/abi/src/lib.rs) plus the two small
 * functions every plugin needs. static inline: nothing to link. See
 * docs/PLUGIN_GUIDE.md. */
#ifndef PRIOSTACK_PLUGIN_H
#define PRIOSTACK_PLUGIN_H

#include <string.h>

#include "priostack_abi.h"

/* A PsStr view of a NUL-terminated string (a parameter name, the plugin's
 * name and version). */
static inline PsStr ps_str(const char *s) {
    PsStr v = {(const uint8_t *)s, strlen(s)};
    return v;
}

/* Copy `msg` into the host's error buffer, truncated to its capacity; the
 * host shows it in the fault that names the task. */
static inline void ps_set_error(PsErrorBuf e, const char *msg) {
    size_t n = strlen(msg);
    if (e.ptr == NULL || e.len == NULL) return;
    if (n > e.cap) n = e.cap;
    memcpy(e.ptr, msg, n);
    *e.len = n;
}

#endif /* PRIOSTACK_PLUGIN_H */
