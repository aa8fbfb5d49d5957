//! `priostack new-plugin NAME [--lang rust|c]`: write a ready-to-build,
//! out-of-tree task plugin project with a passing test.
//!
//! Rust: a crate (`cdylib` + `rlib`) depending on priostack-sdk by path, with
//! a unit test through `priostack_sdk::testing::Harness`. C: a source file,
//! the ABI header copied next to it, a Makefile and a CMakeLists.txt, and a
//! test program (`make test`) that drives the plugin's functions directly.
//! Both templates are the same task: drive one joint to a target position.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Language of the generated plugin.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lang {
    /// A Rust crate against priostack-sdk.
    Rust,
    /// A C project against priostack_abi.h.
    C,
}

/// Arguments of `priostack new-plugin`.
#[derive(clap::Args, Debug)]
pub struct NewPluginArgs {
    /// Plugin name: lowercase letters, digits and `_`, starting with a letter.
    pub name: String,
    /// Language.
    #[arg(long, value_enum, default_value = "rust")]
    pub lang: Lang,
    /// Output folder (default: ./NAME); must not exist or be empty.
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Path of priostack's `core/sdk` for the Rust crate's dependency
    /// (default: the SDK of the checkout this binary was built from).
    #[arg(long)]
    pub sdk: Option<PathBuf>,
}

const HEADER: &str = include_str!("../../abi/include/priostack_abi.h");
const PLUGIN_HEADER: &str = include_str!("../../abi/include/priostack_plugin.h");

/// Check a plugin name.
pub fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// Files of the project, as (relative path, contents).
pub fn files(name: &str, lang: Lang, sdk: &Path) -> Vec<(String, String)> {
    let fill = |t: &str| {
        t.replace("{{name}}", name)
            .replace("{{sdk}}", &sdk.display().to_string())
    };
    match lang {
        Lang::Rust => vec![
            ("Cargo.toml".into(), fill(RUST_CARGO)),
            ("src/lib.rs".into(), fill(RUST_LIB)),
            ("tests/task.rs".into(), fill(RUST_TEST)),
            ("stack.toml".into(), fill(STACK)),
            ("README.md".into(), fill(RUST_README)),
            (".gitignore".into(), "/target\n".into()),
        ],
        Lang::C => vec![
            (format!("{name}.c"), fill(C_SRC)),
            ("test.c".into(), fill(C_TEST)),
            ("include/priostack_abi.h".into(), HEADER.into()),
            ("include/priostack_plugin.h".into(), PLUGIN_HEADER.into()),
            ("Makefile".into(), fill(C_MAKE)),
            ("CMakeLists.txt".into(), fill(C_CMAKE)),
            ("stack.toml".into(), fill(STACK)),
            ("README.md".into(), fill(C_README)),
        ],
    }
}

/// Run `priostack new-plugin`.
pub fn run(args: &NewPluginArgs) -> Result<()> {
    if !valid_name(&args.name) {
        bail!(
            "plugin name `{}`: use lowercase letters, digits and `_`, starting with a letter",
            args.name
        );
    }
    let dir = args
        .dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&args.name));
    if dir.exists()
        && std::fs::read_dir(&dir)
            .with_context(|| format!("{}: cannot read folder", dir.display()))?
            .next()
            .is_some()
    {
        bail!("{}: folder exists and is not empty", dir.display());
    }
    let sdk = match &args.sdk {
        Some(s) => s.clone(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../sdk"),
    };
    let sdk = sdk.canonicalize().with_context(|| {
        format!(
            "priostack-sdk not found at {} (pass --sdk PATH/TO/priostack/core/sdk)",
            sdk.display()
        )
    })?;
    for (rel, text) in files(&args.name, args.lang, &sdk) {
        let path = dir.join(&rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("{}: cannot create folder", parent.display()))?;
        }
        std::fs::write(&path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    println!(
        "wrote {} plugin `{}` in {}",
        match args.lang {
            Lang::Rust => "Rust",
            Lang::C => "C",
        },
        args.name,
        dir.display()
    );
    match args.lang {
        Lang::Rust => println!("next: cd {} && cargo test", dir.display()),
        Lang::C => println!("next: cd {} && make test", dir.display()),
    }
    Ok(())
}

const RUST_CARGO: &str = r#"[package]
name = "{{name}}"
version = "0.1.0"
edition = "2024"
publish = false

[lib]
crate-type = ["cdylib", "rlib"]

[dependencies]
priostack-sdk = { path = "{{sdk}}" }

# Not part of any enclosing workspace.
[workspace]
"#;

const RUST_LIB: &str = r#"//! `{{name}}`: drives one joint towards a target position (a template to edit).
//!
//! Reference form, one row: `J = e_jᵀ`, `ẋ = −gain (q_j − target)`.

use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Form, Output, Setup, Shape, Task, TaskError, validate};

/// `params` of the task (its table in the stack file).
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// Gain, 1/s.
    pub gain: f64,
    /// Joint name.
    pub joint: String,
    /// Target position, rad.
    #[serde(default)]
    pub target: f64,
}

/// The task.
pub struct Task1 {
    gain: f64,
    joint: usize,
    target: f64,
}

impl Task for Task1 {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        let joint = setup
            .joint_names
            .iter()
            .position(|j| *j == params.joint)
            .ok_or_else(|| TaskError::msg(format!("unknown joint `{}`", params.joint)))?;
        Ok(Task1 { gain: params.gain, joint, target: params.target })
    }

    fn shape(&self) -> Shape {
        Shape { max_rows: 1, form: Form::Reference }
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let e = ctx.q()[self.joint] - self.target;
        out.set_rows(1);
        let row = out.jacobian_row(0);
        row.fill(0.0);
        row[self.joint] = 1.0;
        out.reference()[0] = -self.gain * e;
        out.activation()[0] = 1.0;
        out.set_residual(e.abs());
        Ok(())
    }
}

priostack_sdk::export_task!(Task1, name = "{{name}}", version = env!("CARGO_PKG_VERSION"));
"#;

const RUST_TEST: &str = r#"//! The task against hand-computed values, in-process (no host needed).
use priostack_sdk::testing::{Harness, World, setup};
use {{name}}::Task1;

#[test]
fn drives_the_joint_to_its_target() {
    let mut h = Harness::<Task1>::new("gain = 2.0\njoint = \"j1\"\ntarget = 0.5", &setup(3, 4)).unwrap();
    let mut w = World::new(3, 4);
    w.q = vec![0.0, 1.0, 0.0];
    let out = h.update(&w).unwrap();
    assert_eq!(out.rows, 1);
    assert_eq!(out.jacobian, vec![0.0, 1.0, 0.0]);
    assert_eq!(out.reference, vec![-1.0]); // −2 (1 − 0.5)
    assert_eq!(out.activation, vec![1.0]);
}

#[test]
fn unknown_joints_are_refused() {
    let err = Harness::<Task1>::new("gain = 2.0\njoint = \"nope\"", &setup(3, 4)).err().unwrap();
    assert!(err.to_string().contains("unknown joint `nope`"), "{err}");
}
"#;

const STACK: &str = r#"# A stack using the `{{name}}` plugin on the Panda. Point the plugin path at
# the built library (Rust: target/debug, C: this folder), for example:
#   PRIOSTACK_PLUGIN_PATH=target/debug priostack check stack.toml
# and replace the robot path with your priostack checkout's.

[robot]
urdf = "{{sdk}}/../../configs/robots/panda.urdf"
base = "panda_link0"
tip = "panda_tcp"
rate_hz = 1000.0

[[task]]
name = "{{name}}"
plugin = "{{name}}"
params = { gain = 1.0, joint = "panda_joint1", target = 0.3 }

[output]
transport = "sim"
topic = "panda/command"
"#;

const RUST_README: &str = r#"# {{name}}

A priostack task plugin. `cargo test` runs the unit tests; `cargo build`
writes `target/debug/lib{{name}}.so`, which `priostack check stack.toml`
loads (with `PRIOSTACK_PLUGIN_PATH=target/debug`). To check the built
library against the ABI contract, add `priostack-testkit` (priostack's
`core/testkit`) as a dev-dependency and a test
`priostack_testkit::conformance!(conforms, "{{name}}", "gain = 1.0\njoint = \"panda_joint1\"");`.
See priostack's docs/PLUGIN_GUIDE.md.
"#;

const C_SRC: &str = r#"/* {{name}}: drives one joint towards a target position (a template to edit).
 * Reference form, one row: J = e_j^T, reference = -gain (q_j - target).
 * Params: gain (required), joint (index, default 0), target (rad, default 0). */
#include "priostack_plugin.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    uint32_t dof, joint;
    double gain, target;
} Task;

static PsStatus task_create(const PsCreateInfo *info, PsTaskShape *shape, void **instance, PsErrorBuf err) {
    double gain = 0.0, joint = 0.0, target = 0.0;
    if (info->struct_size < sizeof(PsCreateInfo) || info->param_f64 == NULL) {
        ps_set_error(err, "{{name}}: host too old");
        return PS_ERR;
    }
    if (info->param_f64(info->params, ps_str("gain"), &gain) != PS_OK || !(gain > 0.0) || !isfinite(gain)) {
        ps_set_error(err, "{{name}}: params need a finite `gain` > 0");
        return PS_ERR_PARAMS;
    }
    info->param_f64(info->params, ps_str("joint"), &joint);
    info->param_f64(info->params, ps_str("target"), &target);
    if (!(joint >= 0.0 && joint < (double)info->dof) || !isfinite(target)) {
        ps_set_error(err, "{{name}}: `joint` must be a joint index and `target` finite");
        return PS_ERR_PARAMS;
    }
    Task *t = calloc(1, sizeof *t);
    if (t == NULL) return PS_ERR;
    t->dof = info->dof;
    t->joint = (uint32_t)joint;
    t->gain = gain;
    t->target = target;
    shape->max_rows = 1;
    shape->form = PS_FORM_REFERENCE;
    *instance = t;
    return PS_OK;
}

static PsStatus task_update(void *instance, const PsContext *ctx, PsTaskOutput *out, PsErrorBuf err) {
    Task *t = (Task *)instance;
    if (ctx->q.len != t->dof) {
        ps_set_error(err, "{{name}}: q has the wrong length");
        return PS_ERR_INPUT;
    }
    for (uint32_t c = 0; c < t->dof; c++) out->jacobian.ptr[c * out->jacobian.col_stride] = (c == t->joint) ? 1.0 : 0.0;
    double e = ctx->q.ptr[t->joint] - t->target;
    out->reference.ptr[0] = -t->gain * e;
    out->activation.ptr[0] = 1.0;
    out->rows = 1;
    out->residual = fabs(e);
    return PS_OK;
}

static void task_destroy(void *instance) { free(instance); }

PRIOSTACK_EXPORT const PsPluginTable priostack_plugin = {
    PS_ABI_MAJOR, PS_ABI_MINOR, sizeof(PsPluginTable), PS_LAYOUT_HASH,
    {(const uint8_t *)"{{name}}", sizeof("{{name}}") - 1},
    {(const uint8_t *)"0.1.0", 5},
    task_create, task_update, NULL, task_destroy,
};
"#;

const C_TEST: &str = r#"/* Unit test of {{name}}: calls the plugin's table directly with a fake host. */
#include "priostack_abi.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

extern const PsPluginTable priostack_plugin;

static PsStatus param(const void *params, PsStr key, double *out) {
    (void)params;
    if (key.len == 4 && memcmp(key.ptr, "gain", 4) == 0) { *out = 2.0; return PS_OK; }
    if (key.len == 5 && memcmp(key.ptr, "joint", 5) == 0) { *out = 1.0; return PS_OK; }
    if (key.len == 6 && memcmp(key.ptr, "target", 6) == 0) { *out = 0.5; return PS_OK; }
    return PS_ERR_PARAMS;
}

#define CHECK(c) do { if (!(c)) { fprintf(stderr, "FAILED: %s (line %d)\n", #c, __LINE__); return 1; } } while (0)

int main(void) {
    uint8_t msg[256];
    size_t len = 0;
    PsErrorBuf err = {msg, sizeof msg, &len};
    PsCreateInfo info;
    memset(&info, 0, sizeof info);
    info.struct_size = sizeof info;
    info.dof = 3;
    info.param_f64 = param;
    PsTaskShape shape;
    void *inst = NULL;
    CHECK(priostack_plugin.abi_major == PS_ABI_MAJOR);
    CHECK(priostack_plugin.create(&info, &shape, &inst, err) == PS_OK);
    CHECK(shape.max_rows == 1 && shape.form == PS_FORM_REFERENCE);
    double q[3] = {0.0, 1.0, 0.0}, jac[3], ref[1], act[1];
    PsContext ctx;
    memset(&ctx, 0, sizeof ctx);
    ctx.struct_size = sizeof ctx;
    ctx.q.ptr = q;
    ctx.q.len = 3;
    PsTaskOutput out;
    memset(&out, 0, sizeof out);
    PsMatrixMut j = {jac, 1, 3, 3, 1};
    out.jacobian = j;
    out.reference.ptr = ref;
    out.reference.len = 1;
    out.activation.ptr = act;
    out.activation.len = 1;
    CHECK(priostack_plugin.update(inst, &ctx, &out, err) == PS_OK);
    CHECK(out.rows == 1);
    CHECK(jac[0] == 0.0 && jac[1] == 1.0 && jac[2] == 0.0);
    CHECK(fabs(ref[0] - -1.0) < 1e-15); /* -2 (1 - 0.5) */
    priostack_plugin.destroy(inst);
    printf("ok\n");
    return 0;
}
"#;

const C_MAKE: &str = r#"# Builds lib{{name}}.so and its test.
CC ?= cc
CFLAGS ?= -O2 -Wall -Wextra -std=c11

lib{{name}}.so: {{name}}.c include/priostack_abi.h
	$(CC) $(CFLAGS) -shared -fPIC -Iinclude -o $@ {{name}}.c -lm

test_{{name}}: test.c {{name}}.c include/priostack_abi.h
	$(CC) $(CFLAGS) -Iinclude -o $@ test.c {{name}}.c -lm

test: test_{{name}} lib{{name}}.so
	./test_{{name}}

clean:
	rm -f lib{{name}}.so test_{{name}}
.PHONY: test clean
"#;

const C_CMAKE: &str = r#"cmake_minimum_required(VERSION 3.10)
project({{name}} C)
set(CMAKE_C_STANDARD 11)
add_library({{name}} SHARED {{name}}.c)
target_include_directories({{name}} PRIVATE include)
target_link_libraries({{name}} m)
add_executable(test_{{name}} test.c {{name}}.c)
target_include_directories(test_{{name}} PRIVATE include)
target_link_libraries(test_{{name}} m)
enable_testing()
add_test(NAME {{name}} COMMAND test_{{name}})
"#;

const C_README: &str = r#"# {{name}}

A priostack task plugin in C. `make test` builds the library and runs its
unit test; `priostack check stack.toml` (with `PRIOSTACK_PLUGIN_PATH=.`)
loads `lib{{name}}.so`. CMake works too: `cmake -B build && cmake --build build && ctest --test-dir build`.
`include/priostack_abi.h` is a copy of priostack's committed ABI header.
See priostack's docs/PLUGIN_GUIDE.md.
"#;
