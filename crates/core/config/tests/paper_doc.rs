//! docs/paper.md's tables of the experiment's numbers and Table I's gains say exactly what the
//! shipped presets (configs/paper-*.toml, as loaded and resolved) hold: a client written from
//! the docs runs the paper's experiment.

use std::path::{Path, PathBuf};
use torqueloop_config::Config;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..")
}

/// The preset's resolved configuration as TOML.
fn preset(name: &str) -> toml::Table {
    let path = root().join(format!("configs/paper-{name}.toml"));
    let cfg = Config::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    cfg.to_toml().unwrap().parse().unwrap()
}

fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut value = table.get(parts.next()?)?;
    for p in parts {
        value = value.as_table()?.get(p)?;
    }
    Some(value)
}

/// A cell's TOML value: `` `[1.0, 2.0]` `` → the array; "–" → `None`.
fn cell(text: &str) -> Option<toml::Value> {
    let inner = text.trim().strip_prefix('`')?.strip_suffix('`')?;
    let doc: toml::Table = format!("v = {inner}").parse().expect("a TOML value");
    doc.get("v").cloned()
}

/// The rows of the table after the marker `<!-- paper-doc: NAME -->`: (key, cells).
fn table(doc: &str, name: &str) -> Vec<(String, Vec<String>)> {
    let marker = format!("<!-- paper-doc: {name} -->");
    let start = doc
        .find(&marker)
        .unwrap_or_else(|| panic!("no {marker} in docs/paper.md"));
    doc[start + marker.len()..]
        .lines()
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| {
            let cells: Vec<String> = l
                .trim()
                .trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_owned())
                .collect();
            let key = cells[0].trim_matches('`').to_owned();
            (key, cells[2..].to_vec())
        })
        .collect()
}

fn same(doc: &toml::Value, cfg: &toml::Value) -> bool {
    match (doc, cfg) {
        (toml::Value::Array(a), toml::Value::Array(b)) => {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(x, y))
        }
        (a, b) => match (
            a.as_float().or(a.as_integer().map(|i| i as f64)),
            b.as_float(),
        ) {
            (Some(x), Some(y)) => x == y,
            _ => a == b,
        },
    }
}

#[test]
fn the_papers_numbers_in_the_docs_are_the_presets_numbers() {
    let doc = std::fs::read_to_string(root().join("docs/paper.md")).unwrap();
    let presets = ["spsd", "spdhc", "spd", "de99"];
    let loaded: Vec<toml::Table> = presets.iter().map(|p| preset(p)).collect();

    let experiment = table(&doc, "experiment");
    assert!(experiment.len() >= 10, "{experiment:?}");
    assert!(experiment.iter().any(|(k, _)| k == "trajectory.omega"));
    for (key, cells) in &experiment {
        let want = cell(&cells[0]).unwrap_or_else(|| panic!("{key}: no value"));
        for (p, cfg) in presets.iter().zip(&loaded) {
            let got = lookup(cfg, key).unwrap_or_else(|| panic!("{p}: no {key}"));
            assert!(
                same(&want, got),
                "{key}: docs say {want}, paper-{p}.toml has {got}"
            );
        }
    }

    let gains = table(&doc, "gains");
    assert!(gains.len() >= 14, "{gains:?}");
    let mut checked = 0;
    for (key, cells) in &gains {
        assert_eq!(cells.len(), presets.len(), "{key}: {cells:?}");
        for ((p, cfg), text) in presets.iter().zip(&loaded).zip(cells) {
            let Some(want) = cell(text) else {
                assert_eq!(
                    text, "–",
                    "{key} for {p}: {text:?} is neither a value nor –"
                );
                continue;
            };
            let got = lookup(cfg, key).unwrap_or_else(|| panic!("{p}: no {key}"));
            assert!(
                same(&want, got),
                "{key}: docs say {want} for {p}, paper-{p}.toml has {got}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 30, "only {checked} cells checked");
}
