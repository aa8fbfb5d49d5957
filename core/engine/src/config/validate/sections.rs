//! The semantic checks of each part of a stack file: `[robot]`, every
//! input, its perception, and the task list.

use super::*;

pub(super) fn robot(ctx: &Ctx, raw: &RawStack) -> Result<RobotSection> {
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
        package_path: r
            .package_path
            .iter()
            .map(|d| ctx.existing_dir(d, c, "package_path"))
            .collect::<Result<_>>()?,
        span: ctx.span(table),
    })
}

pub(super) fn input(
    ctx: &Ctx,
    name: &Spanned<String>,
    input: &Spanned<RawInput>,
) -> Result<InputSection> {
    let c = format!("input `{}`", name.get_ref());
    check_name(ctx, name, &c, "input")?;
    let i = input.get_ref();
    let kind = *i.kind.get_ref();
    check_topic(ctx, *i.transport.get_ref(), &i.topic, &c)?;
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

pub(super) fn perception(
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

pub(super) fn is_library_path(s: &str) -> bool {
    s.contains('/')
        || s.contains('\\')
        || [".so", ".dylib", ".dll"].iter().any(|ext| s.ends_with(ext))
}

/// `[plugins]`: the isolation defaults of every task; the deadline defaults
/// to [`DEFAULT_DEADLINE_PERIODS`] periods.
pub(super) fn plugin_defaults(ctx: &Ctx, raw: &RawStack, rate_hz: f64) -> Result<IsolationSection> {
    let builtin = IsolationSection {
        isolation: Isolation::None,
        deadline_ms: DEFAULT_DEADLINE_PERIODS * 1000.0 / rate_hz,
        memory_mb: DEFAULT_MEMORY_MB,
        restart: 0,
    };
    match &raw.plugins {
        None => Ok(builtin),
        Some(p) => {
            let p = p.get_ref();
            isolation(
                ctx,
                &builtin,
                (&p.isolation, &p.deadline_ms, &p.memory_mb, &p.restart),
                "[plugins]",
            )
        }
    }
}

type RawIsolationKeys<'a> = (
    &'a Option<Spanned<Isolation>>,
    &'a Option<Spanned<f64>>,
    &'a Option<Spanned<f64>>,
    &'a Option<Spanned<u32>>,
);

/// The isolation keys of a task (or `[plugins]`) over `defaults`.
fn isolation(
    ctx: &Ctx,
    defaults: &IsolationSection,
    (iso, deadline, memory, restart): RawIsolationKeys<'_>,
    c: &str,
) -> Result<IsolationSection> {
    let deadline_ms = opt_positive(ctx, deadline, defaults.deadline_ms, c, "deadline_ms")?;
    let memory_mb = opt_positive(ctx, memory, defaults.memory_mb, c, "memory_mb")?;
    if let Some(m) = memory
        && *m.get_ref() < MIN_MEMORY_MB
    {
        return Err(ctx.invalid(
            m.span(),
            c,
            format!("`memory_mb` must be at least {MIN_MEMORY_MB} (a plugin host needs that much to start)"),
        ));
    }
    let restart = match restart {
        Some(r) if *r.get_ref() > MAX_RESTARTS => {
            return Err(ctx.invalid(
                r.span(),
                c,
                format!(
                    "`restart` must be at most {MAX_RESTARTS}, found {}",
                    r.get_ref()
                ),
            ));
        }
        Some(r) => *r.get_ref(),
        None => defaults.restart,
    };
    Ok(IsolationSection {
        isolation: iso.as_ref().map_or(defaults.isolation, |i| *i.get_ref()),
        deadline_ms,
        memory_mb,
        restart,
    })
}

pub(super) fn tasks(
    ctx: &Ctx,
    raw: &RawStack,
    inputs: &BTreeMap<String, InputSection>,
    doc: &DeTable,
    plugins: &IsolationSection,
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
            isolation: iso,
            deadline_ms,
            memory_mb,
            restart,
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

        let on_error = on_error.as_ref().map_or(OnError::Stop, |e| *e.get_ref());
        let mut isolation = isolation(ctx, plugins, (iso, deadline_ms, memory_mb, restart), &c)?;
        // A restart needs a process to start again and a stack that goes on
        // without the task meanwhile; inherited from `[plugins]` it simply
        // does not apply, written on the task it is a mistake.
        if isolation.restart > 0
            && (isolation.isolation != Isolation::Process || on_error != OnError::DropTask)
        {
            if let Some(r) = restart {
                return Err(ctx.invalid(
                    r.span(),
                    &c,
                    "`restart` needs `isolation = \"process\"` and `on_error = \"drop_task\"`",
                ));
            }
            isolation.restart = 0;
        }

        out.push(TaskSection {
            name: name.get_ref().clone(),
            plugin: plugin_ref,
            plugin_span: ctx.span(plugin.span()),
            uses: used,
            on_error,
            isolation,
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
