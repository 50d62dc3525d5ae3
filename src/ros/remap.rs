//! Topic remapping (`-r FROM:=TO`) at run time: the names the node's topics get, and a
//! [`Tap`] wrapper so that the recorder sees every message under the name it was published on.
//! The rules themselves are [`crate::config::ros_args::remap_name`]'s.

use std::collections::HashMap;

use super::diagnostics::RecorderState;
use super::tap::Tap;
use crate::config::ros_args::{Remap, expand_name, remap_name};

/// The node's base name before `__node` remapping (`NODE:` rules may name it).
pub const ORIGINAL_NAME: &str = "otm_sim";

/// The topic names the node publishes, as written in its code (`~` = the node's private
/// namespace); the recorder's QoS table and the tap wrapper use the same list.
pub const TOPICS: [&str; 6] = [
    "~/material_points",
    "~/nodes",
    "~/status",
    "/diagnostics",
    "/clock",
    "/parameter_events",
];

/// The fully qualified name of `name` in node `node` of `namespace` under `rules`.
pub fn resolve(rules: &[Remap], namespace: &str, node: &str, name: &str) -> Result<String, String> {
    remap_name(rules, name, namespace, node, ORIGINAL_NAME)
}

/// `(name without remapping, name after remapping)` of each of [`TOPICS`], fully qualified.
pub fn topic_table(
    rules: &[Remap],
    namespace: &str,
    node: &str,
) -> Result<Vec<(String, String)>, String> {
    TOPICS
        .iter()
        .map(|t| {
            Ok((
                resolve(&[], namespace, node, t)?,
                resolve(rules, namespace, node, t)?,
            ))
        })
        .collect()
}

/// Warnings for the `-r FROM:=TO` rules (of this node: no `NODE:` prefix, or this node's) whose
/// `FROM` is none of the node's names ([`TOPICS`] and `/rosout`): such a rule remaps nothing.
/// That catches an unquoted `-r ~/material_points:=/cloud`, which bash expands to
/// `/root/material_points:=/cloud` before the node sees it (quote it: `-r '~/material_points:=/cloud'`).
pub fn unmatched_rule_warnings(rules: &[Remap], namespace: &str, node: &str) -> Vec<String> {
    let names: Vec<String> = TOPICS
        .iter()
        .chain(std::iter::once(&super::rosout::ROSOUT))
        .filter_map(|t| expand_name(t, namespace, node).ok())
        .collect();
    rules
        .iter()
        .filter(|r| {
            r.node
                .as_deref()
                .is_none_or(|n| n == node || n == ORIGINAL_NAME)
        })
        .filter_map(|r| {
            let from = expand_name(&r.from, namespace, node).ok()?;
            (!names.contains(&from)).then(|| {
                let home = std::env::var("HOME").ok().filter(|h| h.len() > 1);
                let hint = match home {
                    Some(h) if r.from.starts_with(&h) => format!(
                        " ('{}' looks like a shell's expansion of '~': quote the rule, \
                         -r '~{}:={}')",
                        r.from,
                        &r.from[h.len()..],
                        r.to
                    ),
                    _ => String::new(),
                };
                format!(
                    "remap rule {}:={} matches none of this node's names ({}); it has no \
                     effect{hint}",
                    r.from,
                    r.to,
                    names.join(", ")
                )
            })
        })
        .collect()
}

/// Passes every message on under its remapped name.
pub struct RemappedTap {
    inner: Box<dyn Tap>,
    names: HashMap<String, String>,
}

impl RemappedTap {
    /// Wraps `inner`; `table` as [`topic_table`] gives it.
    pub fn new(inner: Box<dyn Tap>, table: Vec<(String, String)>) -> Self {
        Self {
            inner,
            names: table.into_iter().filter(|(a, b)| a != b).collect(),
        }
    }
}

impl Tap for RemappedTap {
    fn message(&mut self, topic: &str, ros_type: &str, cdr: &[u8], time_ns: i64) {
        let name = self.names.get(topic).map_or(topic, String::as_str);
        self.inner.message(name, ros_type, cdr, time_ns);
    }
    fn state(&self) -> RecorderState {
        self.inner.state()
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;
    use crate::config::ros_args::RosArgs;

    struct Names(Arc<Mutex<Vec<String>>>);
    impl Tap for Names {
        fn message(&mut self, topic: &str, _: &str, _: &[u8], _: i64) {
            self.0.lock().unwrap().push(topic.to_owned());
        }
        fn state(&self) -> RecorderState {
            RecorderState::Disabled
        }
    }

    /// A rule that names none of the node's topics is reported; the ones that do are not.
    #[test]
    fn a_rule_that_matches_nothing_is_reported() {
        let (ros, _) = RosArgs::split([
            "--ros-args",
            "-r",
            "/root/material_points:=/cloud",
            "-r",
            "~/status:=/st",
            "-r",
            "other_node:/x:=/y",
            "-r",
            "diagnostics:=/diag",
        ])
        .unwrap();
        let w = unmatched_rule_warnings(&ros.remaps, "/", "otm_sim");
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with(
                "remap rule /root/material_points:=/cloud matches none of this node's names \
                 (/otm_sim/material_points, "
            ),
            "{}",
            w[0]
        );
        assert!(w[0].contains("it has no effect"), "{}", w[0]);
    }

    #[test]
    fn the_tap_sees_the_remapped_names() {
        let (ros, _) = RosArgs::split([
            "--ros-args",
            "-r",
            "~/material_points:=cloud",
            "-r",
            "/diagnostics:=/diag",
        ])
        .unwrap();
        let table = topic_table(&ros.remaps, "/lab", "sim2").unwrap();
        assert!(table.contains(&("/lab/sim2/status".into(), "/lab/sim2/status".into())));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let mut tap = RemappedTap::new(Box::new(Names(seen.clone())), table);
        for t in [
            "/lab/sim2/material_points",
            "/diagnostics",
            "/clock",
            "/rosout",
        ] {
            tap.message(t, "x/msg/Y", &[], 0);
        }
        assert_eq!(
            *seen.lock().unwrap(),
            ["/lab/cloud", "/diag", "/clock", "/rosout"]
        );
    }
}
