//! Where things are in the parsed document: the extent of a value, the
//! task, input or section an offset belongs to (for serde's errors), and the
//! finiteness of every number under a task's `params`.

use super::*;

/// Smallest byte range covering a value and everything under it (a table's
/// own span is only its header).
pub(super) fn extent(v: &Spanned<DeValue>) -> Range<usize> {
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

pub(super) fn get<'a, 'i>(t: &'a DeTable<'i>, key: &str) -> Option<&'a Spanned<DeValue<'i>>> {
    t.iter().find(|(k, _)| k.get_ref() == key).map(|(_, v)| v)
}

/// Regions of the document and what to call them in messages. Used to name the
/// task / input behind a serde error.
pub(super) fn regions(root: &DeTable) -> Vec<(Range<usize>, String)> {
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
            "plugins",
            "ros2",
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
pub(super) fn context_at(regions: &[(Range<usize>, String)], offset: usize) -> String {
    regions
        .iter()
        .filter(|(r, _)| r.start <= offset && offset < r.end.max(r.start + 1))
        .min_by_key(|(r, _)| r.end - r.start)
        .map_or_else(|| "top level".to_owned(), |(_, c)| c.clone())
}

/// Refuse NaN and infinity anywhere under a task's `params`: a plugin should
/// never be handed a non-finite gain, whatever it does with it.
pub(super) fn finite_params(
    ctx: &Ctx,
    v: &Spanned<DeValue>,
    path: &mut String,
    context: &str,
) -> Result<()> {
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
