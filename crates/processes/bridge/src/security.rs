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
//! * **Nobody speaks through the bridge**, in every mode: no session that connects may put,
//!   delete, reply or declare a queryable (the bridge's own session is local, so its messages
//!   are not checked), so nobody can forge its host's data or answers to its clients. With
//!   `--auth-file`, another bridge may do so under its own host's keys only (`--bridge-user
//!   HOST=USER`), and [`router_acl`] gives a Zenoh router the same rules for a fleet.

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
    /// Other bridges that connect through this one, logged in as users of the auth file: each
    /// may publish and answer under its own host's keys only.
    pub bridge_users: Vec<BridgeUser>,
}

/// A bridge's host and the user it logs in as: only that user may publish, answer or serve
/// queries under `torqueloop/<host>/**`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BridgeUser {
    /// The bridge's `--host`.
    pub host: String,
    /// The user its session logs in with.
    pub user: String,
}

impl std::str::FromStr for BridgeUser {
    type Err = String;

    /// `HOST=USER`.
    fn from_str(text: &str) -> Result<Self, String> {
        let Some((host, user)) = text.split_once('=') else {
            return Err(format!(
                "`{text}` is not HOST=USER (the bridge's --host, the user it logs in as)"
            ));
        };
        crate::keys::check_chunk("host", host)?;
        if user.is_empty() {
            return Err(format!("`{text}`: the user is empty"));
        }
        Ok(Self {
            host: host.to_owned(),
            user: user.to_owned(),
        })
    }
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

/// The keys every authenticated session may read.
const READ_KEYS: [&str; 1] = ["torqueloop/**"];
/// The read-only queries.
const QUERY_KEYS: [&str; 3] = [
    "torqueloop/*/*/live",
    "torqueloop/*/*/latency",
    "torqueloop/*/bridge",
];
/// The queries that change a loop.
const CONTROL_KEYS: [&str; 2] = ["torqueloop/*/*/switch", "torqueloop/*/*/handover"];
/// What speaking for a host means: publishing on its keys, answering for them, serving them.
const SPEAK: [&str; 4] = ["put", "delete", "reply", "declare_queryable"];

/// `torqueloop/<host>/**`: every key of a host.
fn host_keys(host: &str) -> String {
    format!("{}/{host}/**", crate::keys::ROOT)
}

/// Zenoh's access-control configuration with `default_permission: deny`: every authenticated
/// session may read, the `controllers` may also query switch and handover, and each bridge of
/// `bridges` may speak (put, delete, reply, declare a queryable) under its own host's keys
/// only; nobody else may speak under `torqueloop/**`. Queries go out (egress) only where
/// something behind this node answers them: on a `router`, or on a bridge that relays other
/// bridges; a bridge alone answers them itself.
pub fn acl(controllers: &[String], bridges: &[BridgeUser], router: bool) -> Value {
    let mut egress = vec![
        "put",
        "delete",
        "reply",
        "declare_subscriber",
        "declare_queryable",
    ];
    if router || !bridges.is_empty() {
        egress.push("query");
    }
    let mut rules = vec![
        json!({
            "id": "subscribe",
            "messages": ["declare_subscriber"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": READ_KEYS,
        }),
        json!({
            "id": "query-figures",
            "messages": ["query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": QUERY_KEYS,
        }),
        json!({
            "id": "receive",
            "messages": egress,
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": READ_KEYS,
        }),
        json!({
            "id": "control",
            "messages": ["query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": CONTROL_KEYS,
        }),
    ];
    let mut subjects = vec![
        json!({"id": "authenticated"}),
        json!({"id": "controllers", "usernames": controllers}),
    ];
    let mut policies = vec![
        json!({"id": "readers", "rules": ["subscribe", "query-figures", "receive"], "subjects": ["authenticated"]}),
        json!({"id": "operators", "rules": ["control"], "subjects": ["controllers"]}),
    ];
    for (i, b) in bridges.iter().enumerate() {
        let (rule, subject) = (format!("speak-{i}"), format!("bridge-{i}"));
        rules.push(json!({
            "id": rule,
            "messages": SPEAK,
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [host_keys(&b.host)],
        }));
        subjects.push(json!({"id": subject, "usernames": [b.user]}));
        policies.push(
            json!({"id": format!("bridge-of-{}", b.host), "rules": [rule], "subjects": [subject]}),
        );
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The access control of a bridge without authentication: everything is allowed except
/// speaking through it — no session that connects may put, delete, reply or declare a
/// queryable on any key (wildcards included: a put on `torqueloop/*/x/live` lands on every
/// host's `x`), so clients connected to the bridge hear about its host from the bridge alone.
/// They may subscribe and query, which is all `fleet`, `watch` and `switch` do; an
/// unauthenticated bridge therefore relays no other bridge (a fleet uses a router, or
/// `--auth-file` with `--bridge-user`).
pub fn open_acl() -> Value {
    json!({
        "enabled": true,
        "default_permission": "allow",
        "rules": [{
            "id": "only-the-bridge-speaks",
            "messages": SPEAK,
            "flows": ["ingress"],
            "permission": "deny",
            "key_exprs": ["**"],
        }],
        "subjects": [{"id": "anyone"}],
        "policies": [{"rules": ["only-the-bridge-speaks"], "subjects": ["anyone"]}],
    })
}

/// The access control for a Zenoh router (`zenohd`) between bridges and clients, all logged
/// in (usrpwd): `torqueloop-bridge router-acl`.
pub fn router_acl(controllers: &[String], bridges: &[BridgeUser]) -> anyhow::Result<Value> {
    if bridges.is_empty() {
        bail!("name each bridge with --bridge-user HOST=USER: only that user may publish and answer under torqueloop/HOST/**");
    }
    if controllers.is_empty() {
        bail!("name the users who may switch and hand over with --control-user NAME");
    }
    let mut hosts = std::collections::BTreeSet::new();
    for b in bridges {
        if !hosts.insert(&b.host) {
            bail!(
                "host `{}` is named twice: one user speaks for one host",
                b.host
            );
        }
    }
    Ok(acl(controllers, bridges, true))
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
    /// Whether connecting sessions are kept from speaking for the bridge's host (false only
    /// when a --zenoh-config brings access control of its own).
    pub own_keys_guarded: bool,
    /// The user the bridge logs in as where it connects (its --zenoh-config's
    /// `transport/auth/usrpwd/user`).
    pub login: Option<String>,
}

/// The bridge's Zenoh configuration, and what it enforces, for the bridge of `host`.
pub fn bridge_config(o: &SessionOptions, host: &str) -> anyhow::Result<(zenoh::Config, Enforced)> {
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
    let brought_acl = cfg.get_json("access_control/enabled").ok().as_deref() == Some("true");
    let login = cfg
        .get_json("transport/auth/usrpwd/user")
        .ok()
        .and_then(|u| serde_json::from_str::<Option<String>>(&u).ok().flatten());
    let mut enforced = Enforced {
        authentication: false,
        control_users: None,
        own_keys_guarded: !brought_acl,
        login,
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
        for b in &o.bridge_users {
            if !users.contains(&b.user) {
                bail!(
                    "--bridge-user {}={}: no such user in the auth file {} (its users: {})",
                    b.host,
                    b.user,
                    path.display(),
                    users.join(", ")
                );
            }
            if b.host == host {
                bail!("--bridge-user {}={}: `{host}` is this bridge's own host; only this bridge speaks for it", b.host, b.user);
            }
        }
        set(
            &mut cfg,
            "access_control",
            &acl(&controllers, &o.bridge_users, false),
        )?;
        enforced.authentication = true;
        enforced.control_users = Some(controllers);
        enforced.own_keys_guarded = true;
    } else if !o.control_users.is_empty() {
        bail!("--control-user names users of --auth-file; pass --auth-file FILE too");
    } else if !o.bridge_users.is_empty() {
        bail!("--bridge-user names users of --auth-file; pass --auth-file FILE too");
    } else if !brought_acl {
        set(&mut cfg, "access_control", &open_acl())?;
    }
    if o.allow_remote_control && !enforced.authentication {
        // Without our auth file, only a configuration that brings its own deny-by-default
        // access control (mutual TLS with cert_common_names, say) may carry remote control.
        let acl_on = brought_acl;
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
        let (cfg, enforced) = bridge_config(&SessionOptions::default(), "rig").unwrap();
        assert_eq!(
            cfg.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7447"]"#
        );
        assert_eq!(cfg.get_json("scouting/multicast/enabled").unwrap(), "false");
        // Open, except that nobody who connects may speak through the bridge.
        assert_eq!(cfg.get_json("access_control/enabled").unwrap(), "true");
        assert!(cfg
            .get_json("access_control/default_permission")
            .unwrap()
            .contains("allow"));
        let rules = cfg.get_json("access_control/rules").unwrap();
        assert!(rules.contains(r#""**""#), "{rules}");
        assert!(
            rules.contains(r#""declare_queryable""#) && rules.contains(r#""put""#),
            "{rules}"
        );
        assert!(!enforced.authentication);
        assert!(enforced.own_keys_guarded);
    }

    #[test]
    fn remote_control_without_authentication_is_refused() {
        let e = bridge_config(
            &SessionOptions {
                allow_remote_control: true,
                ..Default::default()
            },
            "rig",
        )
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
        let (cfg, enforced) = bridge_config(
            &SessionOptions {
                auth_file: Some(file.clone()),
                control_users: vec!["op".into()],
                allow_remote_control: true,
                ..Default::default()
            },
            "rig",
        )
        .unwrap();
        assert_eq!(enforced.control_users, Some(vec!["op".to_string()]));
        assert_eq!(cfg.get_json("access_control/enabled").unwrap(), "true");
        assert!(cfg
            .get_json("access_control/default_permission")
            .unwrap()
            .contains("deny"));
        let e = bridge_config(
            &SessionOptions {
                auth_file: Some(file.clone()),
                control_users: vec!["mallory".into()],
                ..Default::default()
            },
            "rig",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no such user"), "{e}");
        let _ = std::fs::remove_file(file);
    }

    #[test]
    fn another_bridge_speaks_only_for_its_own_host_and_never_for_ours() {
        let file = temp_file("peers", "op:secret\nrig2:pw\n");
        let rig2: BridgeUser = "rig2=rig2".parse().unwrap();
        let (cfg, _) = bridge_config(
            &SessionOptions {
                auth_file: Some(file.clone()),
                bridge_users: vec![rig2.clone()],
                ..Default::default()
            },
            "rig1",
        )
        .unwrap();
        let rules = cfg.get_json("access_control/rules").unwrap();
        assert!(rules.contains(r#""torqueloop/rig2/**""#), "{rules}");
        assert!(
            !rules.contains("rig1"),
            "nobody is let speak for rig1: {rules}"
        );
        let e = bridge_config(
            &SessionOptions {
                auth_file: Some(file.clone()),
                bridge_users: vec!["rig1=rig2".parse().unwrap()],
                ..Default::default()
            },
            "rig1",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("this bridge's own host"), "{e}");
        let e = bridge_config(
            &SessionOptions {
                bridge_users: vec![rig2],
                ..Default::default()
            },
            "rig1",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("pass --auth-file"), "{e}");
        assert!("rig2"
            .parse::<BridgeUser>()
            .unwrap_err()
            .contains("HOST=USER"));
        assert!("a/b=u".parse::<BridgeUser>().unwrap_err().contains("'/'"));
        let _ = std::fs::remove_file(file);
    }

    #[test]
    fn a_router_acl_names_each_bridge_once_and_forwards_queries() {
        let rig1: BridgeUser = "rig1=b1".parse().unwrap();
        let v = router_acl(&["op".into()], std::slice::from_ref(&rig1)).unwrap();
        assert_eq!(v["default_permission"], "deny");
        let receive = v["rules"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == "receive")
            .unwrap();
        assert!(receive["messages"]
            .as_array()
            .unwrap()
            .contains(&json!("query")));
        let e = router_acl(&["op".into()], &[rig1.clone(), "rig1=b2".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("named twice"), "{e}");
        assert!(router_acl(&[], &[rig1]).is_err());
        assert!(router_acl(&["op".into()], &[]).is_err());
    }
}
