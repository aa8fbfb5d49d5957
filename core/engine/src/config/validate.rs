//! From text to [`Stack`]: TOML syntax, schema (serde), then the semantic checks
//! serde cannot express, each pointing at the offending value.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::raw::{RawInput, RawPerception, RawStack, RawTask};
use super::*;

/// Everything a check needs to build an error.
struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
    dir: PathBuf,
}

type Result<T> = std::result::Result<T, ConfigError>;

impl Ctx<'_> {
    fn span(&self, bytes: Range<usize>) -> TextSpan {
        let (line, column) = line_col(self.text, bytes.start);
        TextSpan {
            bytes,
            line,
            column,
        }
    }

    fn loc(&self, offset: usize) -> Location {
        let (line, column) = line_col(self.text, offset);
        Location {
            file: self.file.to_path_buf(),
            line,
            column,
        }
    }

    fn invalid(
        &self,
        bytes: Range<usize>,
        context: impl Into<String>,
        message: impl Into<String>,
    ) -> ConfigError {
        ConfigError::Invalid {
            loc: self.loc(bytes.start),
            context: context.into(),
            message: message.into(),
        }
    }

    /// A path from the file, resolved against the stack's directory.
    fn resolve(&self, s: &Spanned<String>, context: &str, key: &str) -> Result<PathBuf> {
        if s.get_ref().is_empty() {
            return Err(self.invalid(s.span(), context, format!("`{key}` is an empty path")));
        }
        let p = Path::new(s.get_ref());
        Ok(if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        })
    }

    /// A path that must name an existing file.
    fn existing_file(&self, s: &Spanned<String>, context: &str, key: &str) -> Result<PathBuf> {
        let p = self.resolve(s, context, key)?;
        if !p.is_file() {
            let what = if p.exists() {
                "is not a file"
            } else {
                "does not exist"
            };
            return Err(self.invalid(
                s.span(),
                context,
                format!(
                    "{key} file `{}` {what} (paths are relative to the stack file's directory `{}`)",
                    p.display(),
                    self.dir.display()
                ),
            ));
        }
        Ok(p)
    }
}

/// Finite and > 0.
fn positive(ctx: &Ctx, v: &Spanned<f64>, context: &str, key: &str) -> Result<f64> {
    let x = *v.get_ref();
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(ctx.invalid(
            v.span(),
            context,
            format!("`{key}` must be a finite number > 0, found {x}"),
        ))
    }
}

/// Finite and ≥ 0.
fn non_negative(ctx: &Ctx, v: &Spanned<f64>, context: &str, key: &str) -> Result<f64> {
    let x = *v.get_ref();
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(ctx.invalid(
            v.span(),
            context,
            format!("`{key}` must be a finite number >= 0, found {x}"),
        ))
    }
}

fn opt_positive(
    ctx: &Ctx,
    v: &Option<Spanned<f64>>,
    default: f64,
    context: &str,
    key: &str,
) -> Result<f64> {
    v.as_ref()
        .map_or(Ok(default), |v| positive(ctx, v, context, key))
}

fn at_least_one(
    ctx: &Ctx,
    v: &Option<Spanned<u32>>,
    default: u32,
    context: &str,
    key: &str,
) -> Result<u32> {
    match v {
        None => Ok(default),
        Some(v) if *v.get_ref() >= 1 => Ok(*v.get_ref()),
        Some(v) => Err(ctx.invalid(
            v.span(),
            context,
            format!("`{key}` must be >= 1, found {}", v.get_ref()),
        )),
    }
}

/// Task and input names appear in monitoring keys and messages.
fn check_name(ctx: &Ctx, name: &Spanned<String>, context: &str, what: &str) -> Result<()> {
    let s = name.get_ref();
    if s.is_empty()
        || !s
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(ctx.invalid(
            name.span(),
            context,
            format!(
                "{what} name `{s}` must be non-empty and use only ASCII letters, digits, `_` and `-`"
            ),
        ));
    }
    Ok(())
}

/// Topics and key prefixes must be valid zenoh key expressions without
/// wildcards (iceoryx2 accepts a superset).
fn check_key(ctx: &Ctx, key: &Spanned<String>, context: &str, what: &str) -> Result<()> {
    let s = key.get_ref();
    let bad = s.is_empty()
        || s.starts_with('/')
        || s.ends_with('/')
        || s.contains("//")
        || s.chars()
            .any(|c| c.is_whitespace() || matches!(c, '*' | '$' | '?' | '#'));
    if bad {
        return Err(ctx.invalid(
            key.span(),
            context,
            format!(
                "{what} `{s}` must be a key like `robot/skin`: non-empty, no leading, trailing or double `/`, no whitespace, no `*`, `$`, `?`, `#`"
            ),
        ));
    }
    Ok(())
}

fn limit_vector(
    ctx: &Ctx,
    v: &Option<Vec<Spanned<f64>>>,
    context: &str,
    key: &str,
    table: Range<usize>,
) -> Result<Option<Vec<f64>>> {
    let Some(v) = v else { return Ok(None) };
    if v.is_empty() {
        return Err(ctx.invalid(table, context, format!("`{key}` is empty")));
    }
    v.iter()
        .enumerate()
        .map(|(i, x)| positive(ctx, x, context, &format!("{key}[{i}]")))
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// A name to show for "declared: …" lists.
fn list<'a>(names: impl Iterator<Item = &'a String>) -> String {
    let v: Vec<&str> = names.map(String::as_str).collect();
    if v.is_empty() {
        "none".to_owned()
    } else {
        v.join(", ")
    }
}

/// Smallest byte range covering a value and everything under it (a table's
/// own span is only its header).
fn extent(v: &Spanned<DeValue>) -> Range<usize> {
    let mut r = v.span();
    let mut grow = |s: Range<usize>| {
        r.start = r.start.min(s.start);
        r.end = r.end.max(s.end);
    };
    match v.get_ref() {
        DeValue::Table(t) => {
            for (k, v) in t.iter() {
                grow(k.span());
                grow(extent(v));
            }
        }
        DeValue::Array(a) => {
            for v in a.iter() {
                grow(extent(v));
            }
        }
        _ => {}
    }
    r
}

fn get<'a, 'i>(t: &'a DeTable<'i>, key: &str) -> Option<&'a Spanned<DeValue<'i>>> {
    t.iter().find(|(k, _)| k.get_ref() == key).map(|(_, v)| v)
}

/// Regions of the document and what to call them in messages. Used to name the
/// task / input behind a serde error.
fn regions(root: &DeTable) -> Vec<(Range<usize>, String)> {
    let mut out = Vec::new();
    if let Some(DeValue::Array(tasks)) = get(root, "task").map(|v| v.get_ref()) {
        for (i, t) in tasks.iter().enumerate() {
            let name = t
                .get_ref()
                .as_table()
                .and_then(|t| get(t, "name"))
                .and_then(|n| n.get_ref().as_str());
            let context = match name {
                Some(n) => format!("task `{n}`"),
                None => format!("task #{}", i + 1),
            };
            out.push((extent(t), context));
        }
    }
    for (section, what) in [("inputs", "input"), ("perception", "perception")] {
        if let Some(DeValue::Table(t)) = get(root, section).map(|v| v.get_ref()) {
            for (k, v) in t.iter() {
                let mut r = extent(v);
                r.start = r.start.min(k.span().start);
                out.push((r, format!("{what} `{}`", k.get_ref())));
            }
        }
    }
    for (k, v) in root.iter() {
        let key = k.get_ref();
        let known = [
            "robot",
            "inputs",
            "perception",
            "composer",
            "limits",
            "output",
            "monitor",
            "zenoh",
        ];
        if known.contains(&key.as_ref()) {
            let mut r = extent(v);
            r.start = r.start.min(k.span().start);
            out.push((r, format!("[{key}]")));
        }
    }
    out
}

/// The smallest region containing `offset`: sections may interleave (a
/// `[task.params]` table can follow `[composer]`), the innermost one is meant.
fn context_at(regions: &[(Range<usize>, String)], offset: usize) -> String {
    regions
        .iter()
        .filter(|(r, _)| r.start <= offset && offset < r.end.max(r.start + 1))
        .min_by_key(|(r, _)| r.end - r.start)
        .map_or_else(|| "top level".to_owned(), |(_, c)| c.clone())
}

/// Refuse NaN and infinity anywhere under a task's `params`: a plugin should
/// never be handed a non-finite gain, whatever it does with it.
fn finite_params(ctx: &Ctx, v: &Spanned<DeValue>, path: &mut String, context: &str) -> Result<()> {
    match v.get_ref() {
        DeValue::Float(f) => {
            let s = f.as_str().to_ascii_lowercase();
            if s.contains("nan") || s.contains("inf") {
                return Err(ctx.invalid(
                    v.span(),
                    context,
                    format!(
                        "`{path}` is `{}`: parameters must be finite numbers",
                        f.as_str()
                    ),
                ));
            }
        }
        DeValue::Table(t) => {
            for (k, v) in t.iter() {
                let len = path.len();
                path.push('.');
                path.push_str(k.get_ref());
                finite_params(ctx, v, path, context)?;
                path.truncate(len);
            }
        }
        DeValue::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                finite_params(ctx, v, path, context)?;
                path.truncate(len);
            }
        }
        _ => {}
    }
    Ok(())
}

pub(super) fn load(text: &str, path: &Path) -> Result<Stack> {
    let parent = path.parent().unwrap_or(Path::new(""));
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let dir = std::path::absolute(parent).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ctx = Ctx {
        file: path,
        text,
        dir,
    };

    let doc = DeTable::parse(text).map_err(|e| ConfigError::Syntax {
        loc: ctx.loc(e.span().map_or(0, |s| s.start)),
        message: e.message().to_owned(),
    })?;
    let regions = regions(doc.get_ref());

    let raw: RawStack = toml::from_str(text).map_err(|e| {
        let offset = e.span().map_or(0, |s| s.start);
        ConfigError::Invalid {
            loc: ctx.loc(offset),
            context: context_at(&regions, offset),
            message: e.message().to_owned(),
        }
    })?;

    let plugin_path = raw
        .plugin_path
        .iter()
        .map(|p| ctx.resolve(p, "plugin_path", "plugin_path"))
        .collect::<Result<Vec<_>>>()?;

    let robot = robot(&ctx, &raw)?;
    let inputs = raw
        .inputs
        .iter()
        .map(|(name, input)| Ok((name.get_ref().clone(), self::input(&ctx, name, input)?)))
        .collect::<Result<BTreeMap<_, _>>>()?;
    let perception = perception(&ctx, &raw.perception, &inputs)?;
    let tasks = tasks(&ctx, &raw, &inputs, doc.get_ref())?;

    let composer = match &raw.composer {
        None => ComposerSection::default(),
        Some(c) => {
            let c = c.get_ref();
            ComposerSection {
                damping: opt_positive(&ctx, &c.damping, DEFAULT_DAMPING, "[composer]", "damping")?,
                sigma_threshold: opt_positive(
                    &ctx,
                    &c.sigma_threshold,
                    DEFAULT_SIGMA_THRESHOLD,
                    "[composer]",
                    "sigma_threshold",
                )?,
                projector: c
                    .projector
                    .as_ref()
                    .map_or_else(Projector::default, |p| *p.get_ref()),
            }
        }
    };

    let limits = match &raw.limits {
        None => LimitsSection::default(),
        Some(l) => {
            let l = l.get_ref();
            let c = "[limits]";
            let velocity_scale = match &l.velocity_scale {
                None => DEFAULT_VELOCITY_SCALE,
                Some(v) => {
                    let x = *v.get_ref();
                    if !(x > 0.0 && x <= 1.0) {
                        return Err(ctx.invalid(
                            v.span(),
                            c,
                            format!("`velocity_scale` must be in (0, 1], found {x}"),
                        ));
                    }
                    x
                }
            };
            LimitsSection {
                joint_limit_margin: opt_positive(
                    &ctx,
                    &l.joint_limit_margin,
                    DEFAULT_JOINT_LIMIT_MARGIN,
                    c,
                    "joint_limit_margin",
                )?,
                joint_limit_gain: opt_positive(
                    &ctx,
                    &l.joint_limit_gain,
                    DEFAULT_JOINT_LIMIT_GAIN,
                    c,
                    "joint_limit_gain",
                )?,
                velocity_scale,
                max_overruns: at_least_one(
                    &ctx,
                    &l.max_overruns,
                    DEFAULT_MAX_OVERRUNS,
                    c,
                    "max_overruns",
                )?,
            }
        }
    };

    let o = raw.output.get_ref();
    check_key(&ctx, &o.topic, "[output]", "topic")?;
    let output = OutputSection {
        transport: *o.transport.get_ref(),
        topic: o.topic.get_ref().clone(),
    };

    let monitor = match &raw.monitor {
        None => MonitorSection::default(),
        Some(m) => {
            let m = m.get_ref();
            let c = "[monitor]";
            let key_prefix = match &m.key_prefix {
                None => DEFAULT_KEY_PREFIX.to_owned(),
                Some(k) => {
                    check_key(&ctx, k, c, "key_prefix")?;
                    k.get_ref().clone()
                }
            };
            MonitorSection {
                enabled: m.enabled.unwrap_or(true),
                key_prefix,
                rate_hz: opt_positive(&ctx, &m.rate_hz, DEFAULT_MONITOR_RATE_HZ, c, "rate_hz")?,
                allow_remote_writes: m.allow_remote_writes.unwrap_or(false),
            }
        }
    };

    let zenoh = match raw.zenoh.as_ref().and_then(|z| z.get_ref().config.as_ref()) {
        None => ZenohSection::default(),
        Some(c) => ZenohSection {
            config: Some(ctx.existing_file(c, "[zenoh]", "config")?),
        },
    };

    Ok(Stack {
        path: path.to_path_buf(),
        text: text.to_owned(),
        dir: ctx.dir.clone(),
        plugin_path,
        robot,
        inputs,
        perception,
        tasks,
        composer,
        limits,
        output,
        monitor,
        zenoh,
    })
}

fn robot(ctx: &Ctx, raw: &RawStack) -> Result<RobotSection> {
    let c = "[robot]";
    let r = raw.robot.get_ref();
    let table = raw.robot.span();
    Ok(RobotSection {
        urdf: ctx.existing_file(&r.urdf, c, "URDF")?,
        base: r.base.get_ref().clone(),
        base_span: ctx.span(r.base.span()),
        tip: r.tip.get_ref().clone(),
        tip_span: ctx.span(r.tip.span()),
        rate_hz: opt_positive(ctx, &r.rate_hz, DEFAULT_RATE_HZ, c, "rate_hz")?,
        qdd_max: limit_vector(ctx, &r.qdd_max, c, "qdd_max", table.clone())?,
        jerk_max: limit_vector(ctx, &r.jerk_max, c, "jerk_max", table.clone())?,
        span: ctx.span(table),
    })
}

fn input(ctx: &Ctx, name: &Spanned<String>, input: &Spanned<RawInput>) -> Result<InputSection> {
    let c = format!("input `{}`", name.get_ref());
    check_name(ctx, name, &c, "input")?;
    let i = input.get_ref();
    let kind = *i.kind.get_ref();
    check_key(ctx, &i.topic, &c, "topic")?;
    let calibration = match (kind, &i.calibration) {
        (InputKind::Tactile | InputKind::Tof, Some(cal)) => {
            Some(ctx.existing_file(cal, &c, "calibration")?)
        }
        (InputKind::Tactile | InputKind::Tof, None) => {
            return Err(ctx.invalid(
                input.span(),
                &c,
                format!(
                    "a {} input needs `calibration = \"FILE\"` (its taxel / sensor layout)",
                    kind.as_str()
                ),
            ));
        }
        (_, Some(cal)) => {
            return Err(ctx.invalid(
                cal.span(),
                &c,
                format!(
                    "`calibration` is only used by tactile and tof inputs, this input is {}",
                    kind.as_str()
                ),
            ));
        }
        (_, None) => None,
    };
    Ok(InputSection {
        name: name.get_ref().clone(),
        transport: *i.transport.get_ref(),
        topic: i.topic.get_ref().clone(),
        kind,
        calibration,
        max_age_ms: opt_positive(ctx, &i.max_age_ms, DEFAULT_MAX_AGE_MS, &c, "max_age_ms")?,
        on_stale: i.on_stale.as_ref().map_or(OnStale::Stop, |s| *s.get_ref()),
        span: ctx.span(input.span()),
    })
}

fn perception(
    ctx: &Ctx,
    raw: &BTreeMap<Spanned<String>, Spanned<RawPerception>>,
    inputs: &BTreeMap<String, InputSection>,
) -> Result<BTreeMap<String, PerceptionSection>> {
    let none = RawPerception {
        threshold: None,
        min_taxels: None,
        max_distance: None,
        eps: None,
        min_points: None,
        self_filter_margin: None,
    };
    for (name, table) in raw {
        let c = format!("perception `{}`", name.get_ref());
        match inputs.get(name.get_ref()) {
            None => {
                return Err(ctx.invalid(
                    table.span(),
                    c,
                    format!(
                        "no input `{}` is declared (declared: {})",
                        name.get_ref(),
                        list(inputs.keys())
                    ),
                ));
            }
            Some(i) if !matches!(i.kind, InputKind::Tactile | InputKind::Tof) => {
                return Err(ctx.invalid(
                    table.span(),
                    c,
                    format!(
                        "input `{}` is {}: perception settings exist only for tactile and tof inputs",
                        name.get_ref(),
                        i.kind.as_str()
                    ),
                ));
            }
            Some(_) => {}
        }
    }
    let mut out = BTreeMap::new();
    for (name, input) in inputs {
        let entry = raw.iter().find(|(k, _)| k.get_ref() == name);
        let p = entry.map_or(&none, |(_, v)| v.get_ref());
        let c = format!("perception `{name}`");
        // Keys of the other kind are refused rather than ignored.
        let misplaced = |key: &str, span: Option<Range<usize>>, other: &str, valid: &str| {
            span.map_or(Ok(()), |s| {
                Err(ctx.invalid(
                    s,
                    &c,
                    format!(
                        "`{key}` is a {other} setting but input `{name}` is {} (valid here: {valid})",
                        input.kind.as_str()
                    ),
                ))
            })
        };
        let section = match input.kind {
            InputKind::Tactile => {
                let valid = "threshold, min_taxels";
                misplaced(
                    "max_distance",
                    p.max_distance.as_ref().map(|v| v.span()),
                    "tof",
                    valid,
                )?;
                misplaced("eps", p.eps.as_ref().map(|v| v.span()), "tof", valid)?;
                misplaced(
                    "min_points",
                    p.min_points.as_ref().map(|v| v.span()),
                    "tof",
                    valid,
                )?;
                misplaced(
                    "self_filter_margin",
                    p.self_filter_margin.as_ref().map(|v| v.span()),
                    "tof",
                    valid,
                )?;
                PerceptionSection::Tactile(TactilePerception {
                    threshold: opt_positive(
                        ctx,
                        &p.threshold,
                        DEFAULT_TACTILE_THRESHOLD,
                        &c,
                        "threshold",
                    )?,
                    min_taxels: at_least_one(
                        ctx,
                        &p.min_taxels,
                        DEFAULT_MIN_TAXELS,
                        &c,
                        "min_taxels",
                    )?,
                })
            }
            InputKind::Tof => {
                let valid = "max_distance, eps, min_points, self_filter_margin";
                misplaced(
                    "threshold",
                    p.threshold.as_ref().map(|v| v.span()),
                    "tactile",
                    valid,
                )?;
                misplaced(
                    "min_taxels",
                    p.min_taxels.as_ref().map(|v| v.span()),
                    "tactile",
                    valid,
                )?;
                PerceptionSection::Tof(TofPerception {
                    max_distance: opt_positive(
                        ctx,
                        &p.max_distance,
                        DEFAULT_TOF_MAX_DISTANCE,
                        &c,
                        "max_distance",
                    )?,
                    eps: opt_positive(ctx, &p.eps, DEFAULT_TOF_EPS, &c, "eps")?,
                    min_points: at_least_one(
                        ctx,
                        &p.min_points,
                        DEFAULT_TOF_MIN_POINTS,
                        &c,
                        "min_points",
                    )?,
                    self_filter_margin: match &p.self_filter_margin {
                        None => DEFAULT_SELF_FILTER_MARGIN,
                        Some(v) => non_negative(ctx, v, &c, "self_filter_margin")?,
                    },
                })
            }
            InputKind::JointState | InputKind::Bytes => continue,
        };
        out.insert(name.clone(), section);
    }
    Ok(out)
}

fn is_library_path(s: &str) -> bool {
    s.contains('/')
        || s.contains('\\')
        || [".so", ".dylib", ".dll"].iter().any(|ext| s.ends_with(ext))
}

fn tasks(
    ctx: &Ctx,
    raw: &RawStack,
    inputs: &BTreeMap<String, InputSection>,
    doc: &DeTable,
) -> Result<Vec<TaskSection>> {
    let Some(list_span) = &raw.task else {
        return Err(ctx.invalid(
            0..0,
            "top level",
            "no task declared: a stack needs at least one [[task]]",
        ));
    };
    if list_span.get_ref().is_empty() {
        return Err(ctx.invalid(
            list_span.span(),
            "top level",
            "`task` is empty: a stack needs at least one [[task]]",
        ));
    }
    let de_tasks = get(doc, "task").and_then(|t| t.get_ref().as_array());
    let mut out: Vec<TaskSection> = Vec::new();
    for (index, t) in list_span.get_ref().iter().enumerate() {
        let RawTask {
            name,
            plugin,
            uses,
            on_error,
            params,
        } = t.get_ref();
        let c = format!("task `{}`", name.get_ref());
        check_name(ctx, name, &c, "task")?;
        if let Some(first) = out.iter().find(|o| o.name == *name.get_ref()) {
            return Err(ctx.invalid(
                name.span(),
                &c,
                format!(
                    "duplicate task name: task #{} at line {} is already called `{}`",
                    first.index + 1,
                    first.span.line,
                    first.name
                ),
            ));
        }

        let plugin_ref = if plugin.get_ref().is_empty() {
            return Err(ctx.invalid(plugin.span(), &c, "`plugin` is empty"));
        } else if is_library_path(plugin.get_ref()) {
            PluginRef::Path(ctx.existing_file(plugin, &c, "plugin")?)
        } else {
            PluginRef::Name(plugin.get_ref().clone())
        };

        let mut used: Vec<String> = Vec::with_capacity(uses.len());
        for u in uses {
            if !inputs.contains_key(u.get_ref()) {
                return Err(ctx.invalid(
                    u.span(),
                    &c,
                    format!(
                        "uses undeclared input `{}` (declared: {})",
                        u.get_ref(),
                        list(inputs.keys())
                    ),
                ));
            }
            if used.contains(u.get_ref()) {
                return Err(ctx.invalid(
                    u.span(),
                    &c,
                    format!("uses input `{}` twice", u.get_ref()),
                ));
            }
            used.push(u.get_ref().clone());
        }

        if let Some(p) = de_tasks
            .and_then(|a| a.get(index))
            .and_then(|t| t.get_ref().as_table())
            .and_then(|t| get(t, "params"))
        {
            finite_params(ctx, p, &mut "params".to_owned(), &c)?;
        }

        out.push(TaskSection {
            name: name.get_ref().clone(),
            plugin: plugin_ref,
            plugin_span: ctx.span(plugin.span()),
            uses: used,
            on_error: on_error.as_ref().map_or(OnError::Stop, |e| *e.get_ref()),
            params: params
                .as_ref()
                .map(|p| p.get_ref().clone())
                .unwrap_or_default(),
            index,
            span: ctx.span(t.span()),
        });
    }
    Ok(out)
}
