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
#define PS_LAYOUT_HASH 17290467829385238772ull

/*
 Status returned by every plugin function.
 */
typedef int32_t PsStatus;

/*
 Borrowed UTF-8 string (not NUL-terminated).
 */
typedef struct {
  /*
   First byte.
   */
  const uint8_t *ptr;
  /*
   Length in bytes.
   */
  uintptr_t len;
} PsStr;

/*
 Borrowed read-only slice of `f64`.
 */
typedef struct {
  /*
   First element.
   */
  const double *ptr;
  /*
   Number of elements.
   */
  uintptr_t len;
} PsSlice;

/*
 What `create` receives.
 */
typedef struct {
  /*
   `size_of::<PsCreateInfo>()` as the host knows it.
   */
  uintptr_t struct_size;
  /*
   Number of joints (columns of every Jacobian).
   */
  uint32_t dof;
  /*
   Number of link frames in the context.
   */
  uint32_t links;
  /*
   Link names, `links` entries; index = link index used everywhere.
   */
  const PsStr *link_names;
  /*
   Joint names, `dof` entries.
   */
  const PsStr *joint_names;
  /*
   Index of the end-effector (tip) link.
   */
  uint32_t tip_link;
  /*
   Reserved, zero.
   */
  uint32_t reserved;
  /*
   Lower joint position limits, `dof` entries.
   */
  PsSlice q_min;
  /*
   Upper joint position limits, `dof` entries.
   */
  PsSlice q_max;
  /*
   Joint velocity limits, `dof` entries.
   */
  PsSlice qd_max;
  /*
   Control rate, Hz.
   */
  double rate_hz;
  /*
   Task name from the stack file.
   */
  PsStr task_name;
  /*
   Path of the stack file (for messages and resolving relative paths).
   */
  PsStr stack_path;
  /*
   Full text of the stack file.
   */
  PsStr stack_text;
  /*
   This task's index in the stack's `[[task]]` array; its parameters are
   the table `task[task_index].params` of `stack_text` (absent = empty).
   */
  uint32_t task_index;
  /*
   Number of declared inputs (`uses`).
   */
  uint32_t inputs;
  /*
   Names of the declared inputs, in `uses` order.
   */
  const PsStr *input_names;
  /*
   Opaque pointer to pass to `param_f64`.
   */
  const void *params;
  /*
   Parameter lookup service (valid during `create` only).
   */
  PsStatus (*param_f64)(const void *params, PsStr key, double *out);
} PsCreateInfo;

/*
 What `create` reports back: the size of the output buffers the host must
 provide. Fixed for the life of the instance.
 */
typedef struct {
  /*
   Maximum number of task rows the task will ever fill.
   */
  uint32_t max_rows;
  /*
   `PS_FORM_REFERENCE` or `PS_FORM_GRADIENT`.
   */
  uint32_t form;
} PsTaskShape;

/*
 Error message buffer owned by the host: the plugin writes at most `cap`
 bytes of UTF-8 at `ptr` and stores the length written in `*len`.
 */
typedef struct {
  /*
   Buffer start.
   */
  uint8_t *ptr;
  /*
   Buffer capacity in bytes.
   */
  uintptr_t cap;
  /*
   Where to store the number of bytes written.
   */
  uintptr_t *len;
} PsErrorBuf;

/*
 Pose of a link in the robot base frame.
 */
typedef struct {
  /*
   Origin of the link frame, metres.
   */
  double position[3];
  /*
   Rotation matrix, row-major (`rotation[3 * r + c]`).
   */
  double rotation[9];
} PsFrame;

/*
 Borrowed writable strided matrix: element (r, c) is at
 `ptr[r * row_stride + c * col_stride]`.
 */
typedef struct {
  /*
   Element (0, 0).
   */
  double *ptr;
  /*
   Number of rows.
   */
  uintptr_t rows;
  /*
   Number of columns.
   */
  uintptr_t cols;
  /*
   Distance in elements between two rows.
   */
  uintptr_t row_stride;
  /*
   Distance in elements between two columns.
   */
  uintptr_t col_stride;
} PsMatrixMut;

/*
 One contact found on the tactile skin (Section II-A of the paper).
 */
typedef struct {
  /*
   Link index (into the context's frames) carrying the taxels.
   */
  uint32_t link;
  /*
   Number of taxels in the contact.
   */
  uint32_t taxels;
  /*
   Force-weighted centroid of the contact, base frame, metres.
   */
  double point[3];
  /*
   Unit direction of the force the environment applies on the robot
   (into the robot body, i.e. minus the skin's outward normal), base frame.
   */
  double normal[3];
  /*
   Resultant normal force, in the skin's units (raw counts above baseline).
   */
  double force;
} PsContact;

/*
 One obstacle cluster seen by the proximity sensors (Section II-B, eq. 1).
 */
typedef struct {
  /*
   Link index carrying the sensor closest to the obstacle.
   */
  uint32_t sensor_link;
  /*
   Index of that sensor in its calibration file.
   */
  uint32_t sensor;
  /*
   Cluster centroid `x_o`, base frame, metres.
   */
  double centroid[3];
  /*
   Position `x_p` of the closest sensor, base frame, metres.
   */
  double sensor_position[3];
  /*
   Distance vector `d = x_o - x_p`, base frame, metres.
   */
  double distance[3];
  /*
   Number of points in the cluster.
   */
  uint32_t points;
  /*
   Reserved, zero.
   */
  uint32_t reserved;
} PsObstacle;

/*
 Borrowed bytes.
 */
typedef struct {
  /*
   First byte.
   */
  const uint8_t *ptr;
  /*
   Length in bytes.
   */
  uintptr_t len;
} PsBytes;

/*
 A declared input as the task sees it: its raw bytes, for sensor types the
 host has no perception for.
 */
typedef struct {
  /*
   Input name from the stack file.
   */
  PsStr name;
  /*
   One of the `PS_INPUT_*` kinds.
   */
  uint32_t kind;
  /*
   1 when the latest sample is within its `max_age_ms`.
   */
  uint32_t fresh;
  /*
   Sequence number of the latest sample.
   */
  uint64_t sequence;
  /*
   Timestamp of the latest sample, nanoseconds.
   */
  uint64_t stamp_ns;
  /*
   Payload of the latest sample (borrowed; on shared-memory transports this
   is the shared-memory sample itself).
   */
  PsBytes bytes;
} PsInput;

/*
 Everything a task sees on one cycle. All borrowed, valid for the call.
 */
typedef struct {
  /*
   `size_of::<PsContext>()` as the host knows it.
   */
  uintptr_t struct_size;
  /*
   Controller time since start, seconds.
   */
  double time;
  /*
   Cycle period, seconds.
   */
  double dt;
  /*
   Cycle counter.
   */
  uint64_t cycle;
  /*
   Joint positions, `dof` entries.
   */
  PsSlice q;
  /*
   Joint velocities (last command), `dof` entries.
   */
  PsSlice qd;
  /*
   Link frames in the base frame, `links` entries.
   */
  const PsFrame *frames;
  /*
   Number of frames.
   */
  uintptr_t links;
  /*
   Jacobian service.
   */
  PsStatus (*jacobian)(const void *host, uint32_t link, const double *point, PsMatrixMut out);
  /*
   Opaque host pointer to pass to `jacobian`.
   */
  const void *host;
  /*
   Contacts from the skin inputs this task declared.
   */
  const PsContact *contacts;
  /*
   Number of contacts.
   */
  uintptr_t n_contacts;
  /*
   Obstacles from the proximity inputs this task declared.
   */
  const PsObstacle *obstacles;
  /*
   Number of obstacles.
   */
  uintptr_t n_obstacles;
  /*
   The task's declared inputs, in `uses` order.
   */
  const PsInput *inputs;
  /*
   Number of inputs.
   */
  uintptr_t n_inputs;
} PsContext;

/*
 Borrowed writable slice of `f64`.
 */
typedef struct {
  /*
   First element.
   */
  double *ptr;
  /*
   Number of elements.
   */
  uintptr_t len;
} PsSliceMut;

/*
 Host-owned output buffers of one task, refilled every cycle.
 */
typedef struct {
  /*
   Rows actually filled this cycle (`<= max_rows`); the plugin writes it.
   */
  uint32_t rows;
  /*
   Reserved, zero.
   */
  uint32_t reserved;
  /*
   Task Jacobian, `max_rows × dof`; the first `rows` rows are used.
   */
  PsMatrixMut jacobian;
  /*
   Task-space reference `ẋ`, `max_rows` entries (reference form).
   */
  PsSliceMut reference;
  /*
   Joint-space vector `v`, `dof` entries (gradient form).
   */
  PsSliceMut gradient;
  /*
   Activation in [0, 1] per row, `max_rows` entries.
   */
  PsSliceMut activation;
  /*
   A task-defined scalar for monitoring (for example ‖e‖).
   */
  double residual;
  /*
   A task-defined phase for monitoring (for example the waypoint index).
   */
  uint32_t phase;
  /*
   `PS_FLAG_*` bits.
   */
  uint32_t flags;
} PsTaskOutput;

/*
 The table a plugin exports as its entry symbol. The first four fields are frozen.
 */
typedef struct {
  /*
   Must equal the host's [`ABI_MAJOR`].
   */
  uint32_t abi_major;
  /*
   The plugin's [`ABI_MINOR`]; informative.
   */
  uint32_t abi_minor;
  /*
   `size_of::<PsPluginTable>()` as the plugin was built.
   */
  uintptr_t struct_size;
  /*
   [`LAYOUT_HASH`] as the plugin was built.
   */
  uint64_t layout_hash;
  /*
   Plugin name.
   */
  PsStr name;
  /*
   Plugin version (semver text).
   */
  PsStr version;
  /*
   Create an instance.
   */
  PsStatus (*create)(const PsCreateInfo *info, PsTaskShape *shape, void **instance, PsErrorBuf error);
  /*
   Update an instance.
   */
  PsStatus (*update)(void *instance,
                     const PsContext *context,
                     PsTaskOutput *output,
                     PsErrorBuf error);
  /*
   Reset an instance (may be absent).
   */
  PsStatus (*reset)(void *instance, PsErrorBuf error);
  /*
   Destroy an instance.
   */
  void (*destroy)(void *instance);
} PsPluginTable;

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
