//! Typed task parameters from the stack file, with `file:line:column` errors.
//!
//! The host hands a plugin the whole stack text and its task index; the SDK
//! parses the text with spans kept, finds `task[index].params` and deserialises
//! the plugin's `Params` from it. Errors therefore point into the user's file,
//! whether params are an inline table or a `[task.params]` section.

use serde::de::DeserializeOwned;
use std::path::Path;
use toml::de::{DeTable, DeValue, ValueDeserializer};

/// A task's parameters could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsError {
    /// Where in the stack file (the whole file when the position is unknown).
    pub location: Location,
    /// Task name.
    pub task: String,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for ParamsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: task `{}`: invalid params: {}",
            self.location, self.task, self.message
        )
    }
}

impl std::error::Error for ParamsError {}

pub use priostack_location::{Location, line_col};

/// Deserialise task `task_index`'s `params` table of the stack `text`. A task
/// without `params` gets `P` deserialised from an empty table (so defaults or a
/// "missing field" error apply).
pub fn parse_params<P: DeserializeOwned>(
    text: &str,
    path: &Path,
    task_index: usize,
    task: &str,
) -> Result<P, ParamsError> {
    let err_at = |offset: Option<usize>, message: String| ParamsError {
        location: offset.map_or_else(|| Location::file(path), |o| Location::at(path, text, o)),
        task: task.to_owned(),
        message,
    };
    let doc = DeTable::parse(text)
        .map_err(|e| err_at(e.span().map(|s| s.start), e.message().to_owned()))?;
    let tasks = doc
        .get_ref()
        .iter()
        .find(|(k, _)| k.get_ref() == "task")
        .map(|(_, v)| v)
        .ok_or_else(|| err_at(None, "stack has no [[task]] array".into()))?;
    let DeValue::Array(tasks) = tasks.get_ref() else {
        return Err(err_at(
            Some(tasks.span().start),
            "`task` must be an array of tables".into(),
        ));
    };
    let entry = tasks
        .get(task_index)
        .ok_or_else(|| err_at(None, format!("no task at index {task_index}")))?;
    let DeValue::Table(table) = entry.get_ref() else {
        return Err(err_at(
            Some(entry.span().start),
            "task entry is not a table".into(),
        ));
    };
    let params = table
        .iter()
        .find(|(k, _)| k.get_ref() == "params")
        .map(|(_, v)| v.clone());
    let value = match params {
        Some(v) => v,
        None => {
            let span = entry.span();
            serde_spanned::Spanned::new(span, DeValue::Table(DeTable::new()))
        }
    };
    P::deserialize(ValueDeserializer::from(value))
        .map_err(|e| err_at(e.span().map(|s| s.start), e.message().to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Act {
        on: f64,
        full: f64,
    }

    #[derive(Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct P {
        gain: f64,
        activation: Act,
        #[serde(default)]
        label: String,
    }

    const STACK: &str = "[robot]\nurdf = \"x\"\n\n[[task]]\nname = \"a\"\nparams = { gain = 2.0, activation = { on = 1.0, full = 2.0 } }\n\n[[task]]\nname = \"b\"\n[task.params]\ngain = 3.0\nactivation = { on = 1.0, full = 2.0 }\nlabel = \"x\"\n\n[[task]]\nname = \"c\"\nparams = { gain = \"fast\", activation = { on = 1.0, full = 2.0 } }\n\n[[task]]\nname = \"d\"\n[task.params]\ngain = 1.0\ngian = 2.0\n";

    #[test]
    fn inline_and_section_params() {
        let p: P = parse_params(STACK, Path::new("s.toml"), 0, "a").unwrap();
        assert_eq!(p.gain, 2.0);
        let p: P = parse_params(STACK, Path::new("s.toml"), 1, "b").unwrap();
        assert_eq!((p.gain, p.label.as_str()), (3.0, "x"));
    }

    #[test]
    fn wrong_type_points_at_the_value() {
        let e = parse_params::<P>(STACK, Path::new("s.toml"), 2, "c").unwrap_err();
        let line = STACK.lines().position(|l| l.contains("\"fast\"")).unwrap() + 1;
        let col = STACK
            .lines()
            .nth(line - 1)
            .unwrap()
            .find("\"fast\"")
            .unwrap()
            + 1;
        assert_eq!(e.location.line_col(), Some((line, col)), "{e}");
        assert!(
            e.to_string()
                .starts_with(&format!("s.toml:{line}:{col}: task `c`")),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_points_at_the_key() {
        let e = parse_params::<P>(STACK, Path::new("s.toml"), 3, "d").unwrap_err();
        let line = STACK.lines().position(|l| l.starts_with("gian")).unwrap() + 1;
        assert_eq!(e.location.line, line, "{e}");
        assert!(e.message.contains("gian"), "{e}");
    }

    #[test]
    fn an_error_after_a_non_ascii_comment_points_where_an_editor_shows_it() {
        let text = "# Ünïcödé — ✓ “params”\n[[task]]\nname = \"ü\"\nparams = { gain = \"fast\", activation = { on = 1.0, full = 2.0 } }\n";
        let e = parse_params::<P>(text, Path::new("s.toml"), 0, "ü").unwrap_err();
        assert_eq!(e.location.line_col(), Some((4, 19)), "{e}");
    }

    #[test]
    fn missing_params_means_empty_table() {
        #[derive(Deserialize)]
        struct Opt {
            #[serde(default)]
            k: u32,
        }
        let text = "[[task]]\nname = \"x\"\n";
        let p: Opt = parse_params(text, Path::new("s.toml"), 0, "x").unwrap();
        assert_eq!(p.k, 0);
        let e = parse_params::<P>(text, Path::new("s.toml"), 0, "x").unwrap_err();
        assert!(e.message.contains("gain"), "{e}");
    }
}
