//! Who may do what over Zenoh: the bridge's session configuration.
//!
//! * **Read-only by default.** Without `--allow-remote-control` the bridge declares no
//!   switch or handover queryable: nothing it serves can change the loop.
//! * **Authentication** (`--auth-file FILE`, `user:password` lines): Zenoh's usrpwd
//!   authentication, so every session that connects must log in (one without credentials or
//!   with a wrong password is refused during the handshake, before it can read anything).
//! * **Access control** (with `--auth-file`): Zenoh's ACL with `default_permission: deny`.
//!   Every authenticated session may subscribe to `torqueloop/**` and query the read-only keys
//!   (`live`, `latency`, `bridge`); only the `--control-user` users (default: every user of the
//!   file) may query `torqueloop/*/*/switch` and `…/handover`. Nobody may put, reply or declare
//!   a queryable through the bridge (no spoofed data, no fake switch server). A denied query is
//!   answered at once with no reply; the client then asks `torqueloop/<host>/bridge` and says
//!   why.
//! * **Remote control needs authentication**: `--allow-remote-control` without `--auth-file`
//!   is refused at start, unless a `--zenoh-config` brings its own access control (e.g. for
//!   mutual TLS, keyed on certificate common names) with `default_permission: deny`.

use anyhow::{bail, Context};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// What the bridge's session is configured from (its command line).
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`).
    pub listen: Vec<String>,
    /// Endpoints to connect to (another bridge, a router).
    pub connect: Vec<String>,
    /// Multicast scouting and gossip (off unless asked).
    pub scouting: bool,
    /// `user:password` lines.
    pub auth_file: Option<PathBuf>,
    /// The users allowed to query switch and handover (default: every user of the file).
    pub control_users: Vec<String>,
    /// Serve switch and handover.
    pub allow_remote_control: bool,
    /// A Zenoh configuration file the options above are applied on.
    pub zenoh_config: Option<PathBuf>,
}

/// The default listen endpoint: loopback only.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// The users of an auth file (`user:password` per line, blank lines skipped), checked as Zenoh
/// will read it, so a bad file is refused at start naming its line.
pub fn auth_users(path: &Path) -> anyhow::Result<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the auth file {}", path.display()))?;
    let mut users = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let Some((user, password)) = line.split_once(':') else {
            bail!("{}:{}: not a user:password line", path.display(), i + 1);
        };
        let (user, password) = (user.trim(), password.trim());
        if user.is_empty() || password.is_empty() {
            bail!("{}:{}: empty user or password", path.display(), i + 1);
        }
        users.push(user.to_owned());
    }
    if users.is_empty() {
        bail!("the auth file {} names no user", path.display());
    }
    Ok(users)
}

/// Zenoh's access-control configuration: `default_permission: deny`; every authenticated
/// session may read, the `controllers` may also query switch and handover.
pub fn acl(controllers: &[String]) -> Value {
    let read_keys = ["torqueloop/**"];
    let query_keys = [
        "torqueloop/*/*/live",
        "torqueloop/*/*/latency",
        "torqueloop/*/bridge",
    ];
    let control_keys = ["torqueloop/*/*/switch", "torqueloop/*/*/handover"];
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [
            {
                "id": "subscribe",
                "messages": ["declare_subscriber"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": read_keys,
            },
            {
                "id": "query-figures",
                "messages": ["query"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": query_keys,
            },
            {
                "id": "receive",
                "messages": ["put", "delete", "reply", "declare_subscriber", "declare_queryable"],
                "flows": ["egress"],
                "permission": "allow",
                "key_exprs": read_keys,
            },
            {
                "id": "control",
                "messages": ["query"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": control_keys,
            },
        ],
        "subjects": [
            {"id": "authenticated"},
            {"id": "controllers", "usernames": controllers},
        ],
        "policies": [
            {"id": "readers", "rules": ["subscribe", "query-figures", "receive"], "subjects": ["authenticated"]},
            {"id": "operators", "rules": ["control"], "subjects": ["controllers"]},
        ],
    })
}

fn set(cfg: &mut zenoh::Config, key: &str, value: &Value) -> anyhow::Result<()> {
    cfg.insert_json5(key, &value.to_string())
        .map_err(|e| anyhow::anyhow!("zenoh configuration {key} = {value}: {e}"))
}

/// What the bridge enforces, for its `torqueloop/<host>/bridge` answer and its start line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Enforced {
    /// Sessions must log in (usrpwd).
    pub authentication: bool,
    /// Who may query switch/handover (`None`: the --zenoh-config's own ACL decides).
    pub control_users: Option<Vec<String>>,
}

/// The bridge's Zenoh configuration, and what it enforces.
pub fn bridge_config(o: &SessionOptions) -> anyhow::Result<(zenoh::Config, Enforced)> {
    let mut cfg = match &o.zenoh_config {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| {
            anyhow::anyhow!(
                "cannot read the zenoh configuration {}: {e}",
                path.display()
            )
        })?,
        None => zenoh::Config::default(),
    };
    set(&mut cfg, "mode", &json!("peer"))?;
    let listen = if o.listen.is_empty() && o.zenoh_config.is_none() {
        vec![DEFAULT_LISTEN.to_owned()]
    } else {
        o.listen.clone()
    };
    if !listen.is_empty() {
        set(&mut cfg, "listen/endpoints", &json!(listen))?;
    }
    if !o.connect.is_empty() {
        set(&mut cfg, "connect/endpoints", &json!(o.connect))?;
    }
    if o.zenoh_config.is_none() || o.scouting {
        set(&mut cfg, "scouting/multicast/enabled", &json!(o.scouting))?;
        set(&mut cfg, "scouting/gossip/enabled", &json!(o.scouting))?;
    }
    let mut enforced = Enforced {
        authentication: false,
        control_users: None,
    };
    if let Some(path) = &o.auth_file {
        let users = auth_users(path)?;
        let controllers = if o.control_users.is_empty() {
            users.clone()
        } else {
            for u in &o.control_users {
                if !users.contains(u) {
                    bail!(
                        "--control-user {u}: no such user in the auth file {} (its users: {})",
                        path.display(),
                        users.join(", ")
                    );
                }
            }
            o.control_users.clone()
        };
        let absolute = std::fs::canonicalize(path)
            .with_context(|| format!("cannot read the auth file {}", path.display()))?;
        set(
            &mut cfg,
            "transport/auth/usrpwd/dictionary_file",
            &json!(absolute.display().to_string()),
        )?;
        set(&mut cfg, "access_control", &acl(&controllers))?;
        enforced = Enforced {
            authentication: true,
            control_users: Some(controllers),
        };
    } else if !o.control_users.is_empty() {
        bail!("--control-user names users of --auth-file; pass --auth-file FILE too");
    }
    if o.allow_remote_control && !enforced.authentication {
        // Without our auth file, only a configuration that brings its own deny-by-default
        // access control (mutual TLS with cert_common_names, say) may carry remote control.
        let acl_on = cfg.get_json("access_control/enabled").ok().as_deref() == Some("true");
        let deny = cfg
            .get_json("access_control/default_permission")
            .ok()
            .is_some_and(|p| p.contains("deny"));
        if !(o.zenoh_config.is_some() && acl_on && deny) {
            bail!(
                "remote control needs authenticated sessions: pass --auth-file FILE (user:password lines) and --control-user NAME, or a --zenoh-config whose access_control is enabled with default_permission \"deny\" (mutual TLS: see docs/fleet.md); without --allow-remote-control the bridge is read-only"
            );
        }
    }
    Ok((cfg, enforced))
}

/// A client session's configuration: client mode, connected to `endpoint` only (no scouting),
/// logging in as `user` when given; on `base` (a Zenoh configuration file: a TLS client
/// certificate, say) when given.
pub fn client_config(
    endpoint: &str,
    user: Option<&str>,
    password: Option<&str>,
    base: Option<&Path>,
) -> anyhow::Result<zenoh::Config> {
    let mut cfg = match base {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| {
            anyhow::anyhow!(
                "cannot read the zenoh configuration {}: {e}",
                path.display()
            )
        })?,
        None => zenoh::Config::default(),
    };
    set(&mut cfg, "mode", &json!("client"))?;
    set(&mut cfg, "connect/endpoints", &json!([endpoint]))?;
    set(&mut cfg, "scouting/multicast/enabled", &json!(false))?;
    set(&mut cfg, "scouting/gossip/enabled", &json!(false))?;
    match (user, password) {
        (Some(u), Some(p)) => {
            set(&mut cfg, "transport/auth/usrpwd/user", &json!(u))?;
            set(&mut cfg, "transport/auth/usrpwd/password", &json!(p))?;
        }
        (Some(_), None) => bail!("--user needs --password"),
        (None, Some(_)) => bail!("--password needs --user"),
        (None, None) => {}
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_file(tag: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("tl-bridge-{tag}-{}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn auth_files_are_checked_naming_the_line() {
        let ok = temp_file("ok", "op:secret\n\n viewer : look \n");
        assert_eq!(auth_users(&ok).unwrap(), ["op", "viewer"]);
        let bad = temp_file("bad", "op:secret\nnobody\n");
        let e = auth_users(&bad).unwrap_err().to_string();
        assert!(e.ends_with(":2: not a user:password line"), "{e}");
        let empty = temp_file("empty", "op:\n");
        assert!(auth_users(&empty)
            .unwrap_err()
            .to_string()
            .contains("empty"));
        for p in [ok, bad, empty] {
            let _ = std::fs::remove_file(p);
        }
    }

    #[test]
    fn the_configuration_is_read_only_loopback_and_without_scouting_by_default() {
        let (cfg, enforced) = bridge_config(&SessionOptions::default()).unwrap();
        assert_eq!(
            cfg.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7447"]"#
        );
        assert_eq!(cfg.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(cfg.get_json("access_control/enabled").unwrap(), "false");
        assert!(!enforced.authentication);
    }

    #[test]
    fn remote_control_without_authentication_is_refused() {
        let e = bridge_config(&SessionOptions {
            allow_remote_control: true,
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("remote control needs authenticated sessions"),
            "{e}"
        );
    }

    #[test]
    fn with_an_auth_file_only_control_users_may_query_switch() {
        let file = temp_file("acl", "op:secret\nviewer:look\n");
        let (cfg, enforced) = bridge_config(&SessionOptions {
            auth_file: Some(file.clone()),
            control_users: vec!["op".into()],
            allow_remote_control: true,
            ..Default::default()
        })
        .unwrap();
        assert_eq!(enforced.control_users, Some(vec!["op".to_string()]));
        assert_eq!(cfg.get_json("access_control/enabled").unwrap(), "true");
        assert!(cfg
            .get_json("access_control/default_permission")
            .unwrap()
            .contains("deny"));
        let e = bridge_config(&SessionOptions {
            auth_file: Some(file.clone()),
            control_users: vec!["mallory".into()],
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("no such user"), "{e}");
        let _ = std::fs::remove_file(file);
    }
}
