/* priostack plugin ABI. See docs/PLUGIN_GUIDE.md and README.md (ABI versioning rule). */

#ifndef PRIOSTACK_ABI_H
#define PRIOSTACK_ABI_H

/* Generated from core/abi/src/lib.rs by cbindgen (test `c_header_matches_rust_types`). Do not edit: run `PRIOSTACK_REGEN=1 cargo test -p priostack-abi`. */

#include <stdint.h>
#include <stddef.h>
/* Mark the plugin table symbol as exported from a shared library. */
#if defined(_WIN32)
#define PRIOSTACK_EXPORT __declspec(dllexport)
#else
#define PRIOSTACK_EXPORT __attribute__((visibility("default")))
#endif
/* The entry symbol every plugin exports: `PRIOSTACK_EXPORT const PsPluginTable priostack_plugin = {...};` */
#define PRIOSTACK_ENTRY_SYMBOL "priostack_plugin"


/*
 Major version: a plugin with another major is refused.
 */
#define PS_ABI_MAJOR 1

/*
 Minor version: fields appended at struct ends.
 */
#define PS_ABI_MINOR 0

/*
 Task output form: the task gives a task-space reference `ẋ` (rows values),
 composed through the pseudo-inverse.
 */
#define PS_FORM_REFERENCE 0

/*
 Task output form: the task gives a joint-space vector `v` (dof values),
 added through the current null-space projector (gradient form, eq. 6).
 */
#define PS_FORM_GRADIENT 1

/*
 Output flag: the task has finished (for example the last waypoint reached).
 */
#define PS_FLAG_DONE 1

/*
 Output flag: a milestone (for example a waypoint) was reached this cycle.
 */
#define PS_FLAG_MILESTONE 2

/*
 Input kind: tactile skin frame.
 */
#define PS_INPUT_TACTILE 1

/*
 Input kind: time-of-flight frame.
 */
#define PS_INPUT_TOF 2

/*
 Input kind: anything else, passed as raw bytes.
 */
#define PS_INPUT_BYTES 3

/*
 Hash of the layout of every ABI struct (sizes, alignments and field
 offsets), so that a plugin built against a silently different header is
 refused even when the version numbers agree.

 It is a literal so that the C header carries the same number; the test
 `layout_hash_is_pinned` recomputes it from the Rust types and fails when the
 layout changed without this constant (and the header) being updated.
 */
#define PS_LAYOUT_HASH 3198478046175459052

/*
 Status returned by every plugin function.
 */
typedef int32_t PsStatus;

/*
 Success.
 */
#define PS_OK 0

/*
 Generic failure; the message buffer says why.
 */
#define PS_ERR 1

/*
 The plugin panicked (Rust) or threw (C++); caught at the boundary.
 */
#define PS_ERR_PANIC 2

/*
 The task's parameters could not be read; the message has file:line:column.
 */
#define PS_ERR_PARAMS 3

/*
 An input the task needs is missing or malformed.
 */
#define PS_ERR_INPUT 4

#endif  /* PRIOSTACK_ABI_H */
