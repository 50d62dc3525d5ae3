//! The standard ROS 2 command-line arguments (`--ros-args ... [--]`), as `rcl` reads them.
//!
//! Supported inside a `--ros-args` section (there may be several):
//! - `-p NAME:=VALUE` / `--param NAME:=VALUE` (also `NODE:NAME:=VALUE`, applied when NODE is this
//!   node's name): a parameter override, typed as ROS 2 types YAML scalars;
//! - `--params-file FILE`: a ROS 2 parameter file (see [`super::params_file`]);
//! - `-r FROM:=TO` / `--remap FROM:=TO`: `__node:=NAME` (also `__name`), `__ns:=/NS`, each optionally
//!   prefixed by `NODE:`; other remaps are topic remapping rules (`material_points:=cloud`,
//!   `/diagnostics:=/diag`, `~/status:=/sim/status`, `otm_sim:clock:=/sim_clock`), applied by
//!   [`remap_name`] with the ROS 2 rules;
//! - `--log-level LEVEL`, `--enclave E`, `--disable-rosout-logs`, `--enable-rosout-logs`,
//!   `--disable-stdout-logs`, `--enable-stdout-logs`, `--disable-external-lib-logs`: accepted.
//!
//! Precedence, as in rcl: parameter files in the order given, then `-p` overrides in the order
//! given (a `-p` always wins over a file).

use std::path::PathBuf;

use super::params_file::{ParamOverride, ParamsFile, ParamsFileError, parse_override};

/// Errors in the `--ros-args` section.
#[derive(Debug, thiserror::Error)]
pub enum RosArgsError {
    /// A flag that takes a value was last.
    #[error("--ros-args: '{flag}' needs a value")]
    MissingValue {
        /// The flag.
        flag: String,
    },
    /// An argument that rcl does not know.
    #[error("--ros-args: unknown argument '{argument}'")]
    Unknown {
        /// The argument.
        argument: String,
    },
    /// A remap that is not `FROM:=TO` or names an invalid node name or namespace.
    #[error("--ros-args: bad remap '{argument}': {problem}")]
    Remap {
        /// The argument.
        argument: String,
        /// What is wrong.
        problem: String,
    },
    /// A `-p` value or a parameter file that does not parse.
    #[error(transparent)]
    Params(#[from] ParamsFileError),
}

/// A `-r [NODE:]FROM:=TO` that is not a node-name or namespace remap: a topic (or service)
/// name remapping rule, applied as ROS 2 does (see [`remap_name`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// `NODE:` prefix: the rule applies to that node only.
    pub node: Option<String>,
    /// The name remapped (relative, absolute or `~`-private).
    pub from: String,
    /// Its replacement (relative, absolute or `~`-private).
    pub to: String,
}

/// Expands a topic name to its fully qualified form as rcl does: `/a/b` stays, `~` is the
/// node's fully qualified name (`~/x` is `<ns>/<node>/x`), a relative `a/b` goes under the
/// namespace, and `{node}` / `{ns}` / `{namespace}` are substituted. `Err` says why the name is
/// not a valid ROS 2 topic name (tokens of letters, digits and `_`, not starting with a digit,
/// separated by single `/`).
pub fn expand_name(name: &str, namespace: &str, node: &str) -> Result<String, String> {
    let ns = namespace.trim_end_matches('/');
    let fqn = format!("{ns}/{node}");
    let subst = name
        .replace("{node}", node)
        .replace("{namespace}", ns)
        .replace("{ns}", ns);
    let full = if subst == "~" {
        fqn
    } else if let Some(rest) = subst.strip_prefix("~/") {
        format!("{fqn}/{rest}")
    } else if subst.starts_with('/') {
        subst
    } else {
        format!("{ns}/{subst}")
    };
    let ok = full.len() > 1 && full.starts_with('/') && full[1..].split('/').all(valid_base_name);
    if ok {
        Ok(full)
    } else {
        Err(format!(
            "'{name}' expands to '{full}', which is not a valid topic name (tokens of letters, \
             digits and '_', not starting with a digit, separated by single '/')"
        ))
    }
}

/// The fully qualified name `name` has in node `node` (base name after remapping; `original`
/// is its name before `__node` remapping) in `namespace`, after the remapping rules: as in rcl,
/// the first rule whose expanded FROM equals the expanded name wins and gives its expanded TO;
/// a `NODE:` rule applies only when NODE is the node's name (remapped or original). `Err` names
/// an invalid name or rule.
pub fn remap_name(
    rules: &[Remap],
    name: &str,
    namespace: &str,
    node: &str,
    original: &str,
) -> Result<String, String> {
    let full = expand_name(name, namespace, node)?;
    for r in rules {
        if r.node
            .as_deref()
            .is_some_and(|n| n != node && n != original)
        {
            continue;
        }
        let from = expand_name(&r.from, namespace, node)
            .map_err(|e| format!("remap {}:={}: {e}", r.from, r.to))?;
        if from == full {
            return expand_name(&r.to, namespace, node)
                .map_err(|e| format!("remap {}:={}: {e}", r.from, r.to));
        }
    }
    Ok(full)
}

/// The parsed ROS 2 arguments.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    /// `-r __node:=NAME`.
    pub node_name: Option<String>,
    /// `-r __ns:=/NS` (normalised to start with `/`).
    pub namespace: Option<String>,
    /// Parameter files in order.
    pub params_files: Vec<PathBuf>,
    /// `-p` overrides in order; `node` is the optional `NODE:` prefix.
    pub overrides: Vec<(Option<String>, ParamOverride)>,
    /// Other remaps (topic names), in order.
    pub remaps: Vec<Remap>,
    /// `--log-level`, if given.
    pub log_level: Option<String>,
}

impl RosArgs {
    /// Splits `args` (without the program name) into the ROS arguments and the rest (for the
    /// application's own parser). A `--` ends a `--ros-args` section.
    pub fn split<I, S>(args: I) -> Result<(RosArgs, Vec<String>), RosArgsError>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let mut ros = RosArgs::default();
        let mut rest = Vec::new();
        let mut it = args.into_iter().map(Into::into);
        let mut in_ros = false;
        while let Some(arg) = it.next() {
            if !in_ros {
                if arg == "--ros-args" {
                    in_ros = true;
                } else {
                    rest.push(arg);
                }
                continue;
            }
            let mut value = |flag: &str| {
                it.next().ok_or_else(|| RosArgsError::MissingValue {
                    flag: flag.to_owned(),
                })
            };
            match arg.as_str() {
                "--" => in_ros = false,
                "--ros-args" => {}
                "-p" | "--param" => {
                    let v = value(&arg)?;
                    ros.overrides.push(split_node_prefix(&v)?);
                }
                "--params-file" => ros.params_files.push(PathBuf::from(value(&arg)?)),
                "-r" | "--remap" => {
                    let v = value(&arg)?;
                    ros.remap(&v)?;
                }
                "--log-level" => ros.log_level = Some(value(&arg)?),
                "-e" | "--enclave" => {
                    value(&arg)?;
                }
                "--disable-rosout-logs"
                | "--enable-rosout-logs"
                | "--disable-stdout-logs"
                | "--enable-stdout-logs"
                | "--disable-external-lib-logs"
                | "--enable-external-lib-logs" => {}
                _ => return Err(RosArgsError::Unknown { argument: arg }),
            }
        }
        Ok((ros, rest))
    }

    fn remap(&mut self, argument: &str) -> Result<(), RosArgsError> {
        let bad = |problem: &str| RosArgsError::Remap {
            argument: argument.to_owned(),
            problem: problem.to_owned(),
        };
        let (from, to) = argument
            .split_once(":=")
            .ok_or_else(|| bad("expected FROM:=TO"))?;
        // `node:__ns:=x` applies to `node` only; this process has one node, so accept it when the
        // prefix is present (the caller checks it against the node's original name).
        let (node, from) = match from.rsplit_once(':') {
            Some((n, f)) => (Some(n.to_owned()), f),
            None => (None, from),
        };
        if from.is_empty() || to.is_empty() {
            return Err(bad("expected FROM:=TO with non-empty names"));
        }
        match from {
            "__node" | "__name" => {
                if !valid_base_name(to) {
                    return Err(bad(
                        "a node name is letters, digits and underscores, not starting with a digit",
                    ));
                }
                self.node_name = Some(to.to_owned());
            }
            "__ns" => {
                let ns = if to.starts_with('/') {
                    to.to_owned()
                } else {
                    format!("/{to}")
                };
                let ok =
                    ns == "/" || (!ns.ends_with('/') && ns[1..].split('/').all(valid_base_name));
                if !ok {
                    return Err(bad(
                        "a namespace is /-separated names of letters, digits and underscores",
                    ));
                }
                self.namespace = Some(ns);
            }
            _ => {
                // Checked with a placeholder node so that a typo fails at start-up, not later.
                for n in [from, to] {
                    expand_name(n, "/", "node").map_err(|e| bad(&e))?;
                }
                self.remaps.push(Remap {
                    node,
                    from: from.to_owned(),
                    to: to.to_owned(),
                })
            }
        }
        Ok(())
    }

    /// The node's fully qualified name after remapping, from its default base name.
    pub fn node_fqn(&self, default_name: &str) -> String {
        let name = self.node_name.as_deref().unwrap_or(default_name);
        match self.namespace.as_deref() {
            None | Some("/") => format!("/{name}"),
            Some(ns) => format!("{ns}/{name}"),
        }
    }

    /// Every parameter override for the node `node_fqn` (whose base name before remapping is
    /// `original_name`), in the order they apply: files first, then `-p`.
    pub fn resolve_overrides(
        &self,
        node_fqn: &str,
        original_name: &str,
    ) -> Result<Vec<ParamOverride>, RosArgsError> {
        let mut out = Vec::new();
        for path in &self.params_files {
            out.extend(ParamsFile::load_named(path)?.params_for(node_fqn));
        }
        let base = node_fqn.rsplit('/').next().unwrap_or(node_fqn);
        for (node, o) in &self.overrides {
            match node {
                Some(n) if n != base && n != original_name && n != node_fqn => {}
                _ => out.push(o.clone()),
            }
        }
        Ok(out)
    }
}

fn split_node_prefix(arg: &str) -> Result<(Option<String>, ParamOverride), RosArgsError> {
    // `node:name:=value`: the first ':' before ':=' separates a node name.
    let name_part = arg.split_once(":=").map_or(arg, |(n, _)| n);
    if let Some((node, _)) = name_part.split_once(':') {
        let rest = &arg[node.len() + 1..];
        return Ok((Some(node.to_owned()), parse_override(rest)?));
    }
    Ok((None, parse_override(arg)?))
}

fn valid_base_name(s: &str) -> bool {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

#[cfg(test)]
mod tests {
    use super::super::params_file::ParamValue;
    use super::*;

    fn split(args: &[&str]) -> (RosArgs, Vec<String>) {
        RosArgs::split(args.iter().copied()).expect("parses")
    }

    #[test]
    fn full_command_line() {
        let (ros, rest) = split(&[
            "headless",
            "--scene",
            "s.yaml",
            "--ros-args",
            "-p",
            "kappa:=0.01",
            "--param",
            "rate_hz:=30",
            "--params-file",
            "p.yaml",
            "-r",
            "__node:=sim2",
            "-r",
            "__ns:=/lab",
            "-r",
            "chatter:=talk",
            "--log-level",
            "debug",
            "--",
            "--until",
            "1.0",
        ]);
        assert_eq!(rest, ["headless", "--scene", "s.yaml", "--until", "1.0"]);
        assert_eq!(ros.node_name.as_deref(), Some("sim2"));
        assert_eq!(ros.namespace.as_deref(), Some("/lab"));
        assert_eq!(ros.node_fqn("otm_sim"), "/lab/sim2");
        assert_eq!(ros.params_files, [PathBuf::from("p.yaml")]);
        assert_eq!(ros.overrides[0].1.value, ParamValue::Double(0.01));
        // `30` is an integer, as in ROS 2.
        assert_eq!(ros.overrides[1].1.value, ParamValue::Integer(30));
        assert_eq!(
            ros.remaps,
            [Remap {
                node: None,
                from: "chatter".into(),
                to: "talk".into()
            }]
        );
        assert_eq!(ros.log_level.as_deref(), Some("debug"));
    }

    #[test]
    fn defaults_and_namespace_without_slash() {
        let (ros, rest) = split(&[]);
        assert!(rest.is_empty());
        assert_eq!(ros.node_fqn("otm_sim"), "/otm_sim");
        let (ros, _) = split(&["--ros-args", "-r", "__ns:=robot1"]);
        assert_eq!(ros.node_fqn("otm_sim"), "/robot1/otm_sim");
    }

    #[test]
    fn errors() {
        let e = RosArgs::split(["--ros-args", "-p"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("'-p' needs a value"), "{e}");
        let e = RosArgs::split(["--ros-args", "--bogus"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--bogus"), "{e}");
        let e = RosArgs::split(["--ros-args", "-r", "__node:=9x"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("9x"), "{e}");
        let e = RosArgs::split(["--ros-args", "-p", "kappa:=[1, 2.0]"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("kappa:=[1, 2.0]"), "{e}");
    }

    #[test]
    fn topic_remapping_follows_the_ros2_rules() {
        let (ros, _) = split(&[
            "--ros-args",
            "-r",
            "material_points:=cloud",
            "--remap",
            "/diagnostics:=/diag",
            "-r",
            "~/status:=/sim/status",
            "-r",
            "other:clock:=/never",
            "-r",
            "otm_sim:clock:=/sim_clock",
            "-r",
            "/otm_sim/nodes:=~/mesh",
        ]);
        let r = |name: &str, ns: &str, node: &str| {
            remap_name(&ros.remaps, name, ns, node, "otm_sim").unwrap()
        };
        // A relative FROM expands in the node's namespace: `material_points` is
        // `/material_points`, not the private `~/material_points`.
        assert_eq!(
            r("~/material_points", "/", "otm_sim"),
            "/otm_sim/material_points"
        );
        assert_eq!(r("material_points", "/", "otm_sim"), "/cloud");
        assert_eq!(r("/diagnostics", "/", "otm_sim"), "/diag");
        assert_eq!(r("/diagnostics", "/lab", "sim2"), "/diag");
        assert_eq!(r("~/status", "/", "otm_sim"), "/sim/status");
        // `~` follows the node: in /lab as sim2 the rule's FROM is /lab/sim2/status.
        assert_eq!(r("~/status", "/lab", "sim2"), "/sim/status");
        // Node-specific rules: `other:` never applies; `otm_sim:` applies to the node whose
        // original name is otm_sim, whatever __node renamed it to.
        assert_eq!(r("/clock", "/", "otm_sim"), "/sim_clock");
        assert_eq!(r("/clock", "/", "renamed"), "/sim_clock");
        assert_eq!(r("/otm_sim/nodes", "/", "otm_sim"), "/otm_sim/mesh");
        // Untouched names are only expanded.
        assert_eq!(r("~/nodes", "/lab", "sim2"), "/lab/sim2/nodes");
        assert_eq!(r("other", "/lab", "sim2"), "/lab/other");
        // `otm_sim:clock` is relative: it matches `clock` in the node's namespace, and applies
        // to this node (original name otm_sim) under any name.
        assert_eq!(r("clock", "/lab", "sim2"), "/sim_clock");
        // The first matching rule wins.
        let (two, _) = split(&["--ros-args", "-r", "a:=b", "-r", "a:=c"]);
        assert_eq!(remap_name(&two.remaps, "a", "/", "n", "n").unwrap(), "/b");
        assert_eq!(ros.remaps[3].node.as_deref(), Some("other"));
    }

    #[test]
    fn bad_remaps_name_the_problem() {
        for bad in ["points:=9cloud", "points:=", ":=x", "a//b:=c", "x:=y/"] {
            let e = RosArgs::split(["--ros-args", "-r", bad])
                .unwrap_err()
                .to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert!(expand_name("{node}/x", "/ns", "n").unwrap() == "/ns/n/x");
        assert!(expand_name("~", "/", "n").unwrap() == "/n");
    }

    #[test]
    fn node_prefixed_overrides_and_precedence() {
        let dir = std::env::temp_dir().join(format!("otm_ros_args_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("p.yaml");
        std::fs::write(
            &file,
            "otm_sim:\n  ros__parameters:\n    kappa: 0.5\n    frame_id: map\n",
        )
        .unwrap();
        let (ros, _) = RosArgs::split([
            "--ros-args",
            "-p",
            "kappa:=0.25",
            "--params-file",
            file.to_str().unwrap(),
            "-p",
            "other:rate_hz:=5.0",
            "-p",
            "otm_sim:rate_hz:=7.0",
        ])
        .unwrap();
        let o = ros.resolve_overrides("/otm_sim", "otm_sim").unwrap();
        let pairs: Vec<(&str, &ParamValue)> =
            o.iter().map(|o| (o.name.as_str(), &o.value)).collect();
        assert_eq!(
            pairs,
            [
                ("kappa", &ParamValue::Double(0.5)),
                ("frame_id", &ParamValue::String("map".into())),
                // `-p` comes after the file even though it was given first.
                ("kappa", &ParamValue::Double(0.25)),
                ("rate_hz", &ParamValue::Double(7.0)),
            ]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
