//! ROS 2 names as rmw_zenoh writes them (here, below the engine, so that
//! the stack file's checks and the `ros2` transport share one rule): a topic's fully qualified name
//! (`/ns/topic`), its form in a data key expression (outer slashes
//! stripped, inner ones kept) and in a liveliness token (every `/` → `%`).

/// Why a name is not a valid ROS 2 name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{name}` is not a valid ROS 2 {what}: {why}")]
pub struct NameError {
    /// The name as given.
    pub name: String,
    /// "topic" / "namespace" / "node name".
    pub what: &'static str,
    /// The rule it breaks.
    pub why: &'static str,
}

fn check_tokens(name: &str, what: &'static str) -> Result<(), NameError> {
    let err = |why| NameError {
        name: name.to_owned(),
        what,
        why,
    };
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() {
        return Err(err("empty"));
    }
    if body.ends_with('/') {
        return Err(err("ends with `/`"));
    }
    for token in body.split('/') {
        if token.is_empty() {
            return Err(err("contains `//`"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(err("a part starts with a digit"));
        }
        if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(err("only letters, digits, `_` and `/` are allowed"));
        }
        if token.contains("__") {
            return Err(err("contains `__`"));
        }
    }
    Ok(())
}

/// A node name: one token.
pub fn node_name(name: &str) -> Result<&str, NameError> {
    check_tokens(name, "node name")?;
    if name.contains('/') {
        return Err(NameError {
            name: name.to_owned(),
            what: "node name",
            why: "contains `/`",
        });
    }
    Ok(name)
}

/// A namespace, fully qualified (`""` and `"/"` are the root, `""`).
pub fn namespace(ns: &str) -> Result<String, NameError> {
    if ns.is_empty() || ns == "/" {
        return Ok(String::new());
    }
    check_tokens(ns, "namespace")?;
    Ok(format!("/{}", ns.trim_start_matches('/')))
}

/// The fully qualified name of `topic` in namespace `ns` (from
/// [`namespace`]): absolute names stay, relative ones are put under `ns`.
/// `~` (private names) is not supported.
pub fn fully_qualified(topic: &str, ns: &str) -> Result<String, NameError> {
    check_tokens(topic, "topic")?;
    Ok(if topic.starts_with('/') {
        topic.to_owned()
    } else {
        format!("{ns}/{topic}")
    })
}

/// `/a/b` → `a/b`: the topic part of a data key expression.
pub fn key_part(fq: &str) -> &str {
    fq.trim_start_matches('/').trim_end_matches('/')
}

/// `/a/b` → `%a%b`; `""` → `%` (liveliness tokens have no empty parts).
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        return "%".into();
    }
    name.replace('/', "%")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_rmw_zenoh() {
        assert_eq!(
            fully_qualified("joint_states", "").unwrap(),
            "/joint_states"
        );
        assert_eq!(
            fully_qualified("commands", "/arm").unwrap(),
            "/arm/commands"
        );
        assert_eq!(fully_qualified("/x/y", "/arm").unwrap(), "/x/y");
        assert_eq!(key_part("/robot1/chatter"), "robot1/chatter");
        assert_eq!(
            mangle("/forward_velocity_controller/commands"),
            "%forward_velocity_controller%commands"
        );
        assert_eq!(mangle(""), "%");
        assert_eq!(namespace("robot1").unwrap(), "/robot1");
        assert_eq!(namespace("/").unwrap(), "");
    }

    #[test]
    fn bad_names_say_why() {
        for (n, why) in [
            ("a//b", "`//`"),
            ("a/", "ends with"),
            ("1abc", "digit"),
            ("a-b", "letters"),
            ("a/*", "letters"),
            ("", "empty"),
            ("a__b", "`__`"),
        ] {
            let e = fully_qualified(n, "").unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("topic"), "{n}: {e}");
        }
        assert!(node_name("a/b").is_err());
    }
}
