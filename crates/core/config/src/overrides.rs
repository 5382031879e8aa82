//! `--set section.key=value`: applied to the parsed configuration, key by key, against the full
//! schema (defaults included), so an unknown key is refused with the keys that do exist.

use crate::{Config, ConfigError};
use serde::Deserialize;
use toml::{Table, Value};

/// Parses a `--set` value as TOML (`1.5`, `[1, 2]`, `true`, `"spd"`); a bare word that is not
/// TOML is taken as a string, so `controller.variant=spd` works unquoted.
fn parse_value(raw: &str) -> Value {
    let raw = raw.trim();
    match toml::from_str::<Table>(&format!("v = {raw}")) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| Value::String(raw.to_owned())),
        Err(_) => Value::String(raw.to_owned()),
    }
}

/// Applies `overrides` in order; returns the configuration and the keys that were set.
pub(crate) fn apply(
    base: Config,
    overrides: &[String],
) -> Result<(Config, Vec<String>), ConfigError> {
    if overrides.is_empty() {
        return Ok((base, Vec::new()));
    }
    let mut table = Table::try_from(&base).map_err(|e| ConfigError::Parse {
        origin: "configuration".into(),
        message: e.to_string(),
    })?;
    let mut keys = Vec::new();
    for arg in overrides {
        let fail = |message: String| ConfigError::Override {
            arg: arg.clone(),
            message,
        };
        let (key, raw) = arg
            .split_once('=')
            .ok_or_else(|| fail("expected section.key=value".into()))?;
        let key = key.trim();
        let path: Vec<&str> = key.split('.').collect();
        if path.len() < 2 || path.iter().any(|p| p.is_empty()) {
            return Err(fail(format!(
                "`{key}` is not a section.key path (sections: {})",
                names(&table)
            )));
        }
        let mut node = &mut table;
        for (depth, part) in path[..path.len() - 1].iter().enumerate() {
            let known = names(node);
            node = match node.get_mut(*part) {
                Some(Value::Table(t)) => t,
                Some(_) => {
                    return Err(fail(format!(
                        "`{}` is a value, not a section",
                        path[..=depth].join(".")
                    )))
                }
                None => {
                    return Err(fail(format!(
                        "unknown section `{}`; known here: {known}",
                        path[..=depth].join(".")
                    )))
                }
            };
        }
        let leaf = path[path.len() - 1];
        match node.get(leaf) {
            // A retired key is not in the serialized defaults; validation says why it went.
            None if RETIRED_KEYS.contains(&key) => {}
            None => {
                return Err(fail(format!(
                    "unknown key `{key}`; the keys of [{}] are: {}",
                    path[..path.len() - 1].join("."),
                    names(node)
                )))
            }
            Some(Value::Table(_)) => {
                return Err(fail(format!(
                    "`{key}` is a section; set one of its keys: {}",
                    match node.get(leaf) {
                        Some(Value::Table(t)) => names(t),
                        _ => String::new(),
                    }
                )))
            }
            Some(_) => {}
        }
        node.insert(leaf.to_owned(), parse_value(raw));
        // Re-read after each override so the error names the argument that broke it.
        Config::deserialize(table.clone())
            .map_err(|e| fail(e.to_string().trim_end().to_owned()))?;
        keys.push(key.to_owned());
    }
    let config = Config::deserialize(table).map_err(|e| ConfigError::Parse {
        origin: "--set".into(),
        message: e.to_string(),
    })?;
    Ok((config, keys))
}

/// Keys that are still read (old run directories carry them) but only to be refused with a
/// reason when they ask for what was removed (`validate`).
const RETIRED_KEYS: &[&str] = &["ipc.transport"];

fn names(t: &Table) -> String {
    t.keys().cloned().collect::<Vec<_>>().join(", ")
}
