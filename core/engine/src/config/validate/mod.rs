//! From text to [`Stack`]: TOML syntax, schema (serde), then the semantic checks
//! serde cannot express, each pointing at the offending value.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::raw::{RawInput, RawPerception, RawStack, RawTask};
use super::*;

mod regions;
mod sections;

use regions::*;
use sections::*;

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
        Location::at(self.file, self.text, offset)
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

    /// A path that must name an existing directory.
    fn existing_dir(&self, s: &Spanned<String>, context: &str, key: &str) -> Result<PathBuf> {
        let p = self.resolve(s, context, key)?;
        if !p.is_dir() {
            return Err(self.invalid(
                s.span(),
                context,
                format!(
                    "{key} entry `{}` is not a directory (paths are relative to the stack file's directory `{}`)",
                    p.display(),
                    self.dir.display()
                ),
            ));
        }
        Ok(p)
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

/// A topic of `transport`: a ROS 2 name for `ros2`, else a key.
fn check_topic(
    ctx: &Ctx,
    transport: Transport,
    topic: &Spanned<String>,
    context: &str,
) -> Result<()> {
    if transport != Transport::Ros2 {
        return check_key(ctx, topic, context, "topic");
    }
    ros2_name(ctx, topic, context, "topic")
}

fn ros2_name(ctx: &Ctx, name: &Spanned<String>, context: &str, what: &str) -> Result<()> {
    use priostack_wire::ros2_names;
    let s = name.get_ref();
    let r = match what {
        "node" => ros2_names::node_name(s).map(|_| ()),
        "namespace" => ros2_names::namespace(s).map(|_| ()),
        _ => ros2_names::fully_qualified(s, "").map(|_| ()),
    };
    r.map_err(|e| ctx.invalid(name.span(), context, format!("{what}: {e}")))
}

/// `v` if it is one of `choices` (value, what it means), else an error
/// listing them.
fn one_of(
    ctx: &Ctx,
    v: &Spanned<String>,
    context: &str,
    key: &str,
    choices: &[(&str, &str)],
) -> Result<String> {
    let s = v.get_ref();
    if choices.iter().any(|(c, _)| c == s) {
        return Ok(s.clone());
    }
    let list: Vec<String> = choices
        .iter()
        .map(|(c, what)| match what {
            &"" => format!("\"{c}\""),
            what => format!("\"{c}\" ({what})"),
        })
        .collect();
    Err(ctx.invalid(
        v.span(),
        context,
        format!("`{key}` is {}, not `{s}`", list.join(" or ")),
    ))
}

/// `[ros2]`.
fn ros2(ctx: &Ctx, raw: &RawStack) -> Result<Ros2Section> {
    let mut out = Ros2Section::default();
    let Some(r) = &raw.ros2 else { return Ok(out) };
    let r = r.get_ref();
    let c = "[ros2]";
    if let Some(d) = &r.domain_id {
        // ROS 2 domain ids are 0..=232 (DDS port arithmetic; rmw_zenoh keeps the range).
        let v = *d.get_ref();
        if !(0..=232).contains(&v) {
            return Err(ctx.invalid(d.span(), c, format!("`domain_id` {v} is outside 0..=232")));
        }
        out.domain_id = Some(v as u32);
    }
    if let Some(e) = &r.router {
        let v = e.get_ref();
        let ok = v.split_once('/').is_some_and(|(proto, addr)| {
            !proto.is_empty()
                && proto.chars().all(|c| c.is_ascii_alphanumeric())
                && !addr.is_empty()
        });
        if !ok {
            return Err(ctx.invalid(
                e.span(),
                c,
                format!("`router` `{v}` is not a zenoh endpoint like `tcp/127.0.0.1:7447`"),
            ));
        }
        out.router = v.clone();
    }
    if let Some(m) = &r.mode {
        out.mode = one_of(ctx, m, c, "mode", &[("client", ""), ("peer", "")])?;
    }
    if let Some(n) = &r.node {
        ros2_name(ctx, n, c, "node")?;
        out.node = n.get_ref().clone();
    }
    if let Some(n) = &r.namespace {
        ros2_name(ctx, n, c, "namespace")?;
        out.namespace = n.get_ref().clone();
    }
    if let Some(a) = &r.attachment {
        let kinds = [("current", "rmw_zenoh >= 0.2.4"), ("jazzy_0_2_3", "")];
        out.attachment = one_of(ctx, a, c, "attachment", &kinds)?;
    }
    if let Some(t) = &r.stop_topic {
        ros2_name(ctx, t, c, "stop_topic")?;
        out.stop_topic = t.get_ref().clone();
    }
    if let Some(t) = &r.monitor_topic {
        ros2_name(ctx, t, c, "monitor_topic")?;
        out.monitor_topic = t.get_ref().clone();
    }
    if let Some(t) = &r.stamps {
        let kinds = [
            ("header", "header.stamp"),
            ("source", "the publication time"),
        ];
        out.stamps = one_of(ctx, t, c, "stamps", &kinds)?;
    }
    Ok(out)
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
    let plugins = plugin_defaults(&ctx, &raw, robot.rate_hz)?;
    let tasks = tasks(&ctx, &raw, &inputs, doc.get_ref(), &plugins)?;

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
                stall_ms: l
                    .stall_ms
                    .as_ref()
                    .map(|v| positive(&ctx, v, c, "stall_ms"))
                    .transpose()?,
            }
        }
    };

    let o = raw.output.get_ref();
    check_topic(&ctx, *o.transport.get_ref(), &o.topic, "[output]")?;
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
        ros2: ros2(&ctx, &raw)?,
    })
}
