//! The parameter model: declarations, checks, sets, presets.

use super::*;
use crate::config::params_file::{ParamOverride, ParamValue};
use crate::solver::{PRESETS, Settings};

fn store() -> ParamStore {
    ParamStore::new(declarations())
}
fn d(v: f64) -> Option<ParamValue> {
    Some(ParamValue::Double(v))
}

#[test]
fn defaults() {
    let s = store();
    assert_eq!(s.double("rate_hz"), 30.0);
    assert_eq!(s.double("diagnostic_updater.period"), 1.0);
    assert_eq!(s.string("frame_id"), "world");
    assert_eq!(s.vector3("advection.center"), [0.0; 3]);
    assert_eq!(s.integer("publish.every_n_ticks"), 1);
}

#[test]
fn rejected_sets_name_the_limit_and_change_nothing() {
    let mut s = store();
    let before = s.clone();
    let cases: Vec<(&str, Option<ParamValue>, &str)> = vec![
        ("kappa", d(-1.0), "[0, 1000]"),
        ("kappa", d(f64::NAN), "finite"),
        ("kappa", Some(ParamValue::Integer(1)), "{double}"),
        ("decay_rate", d(-1.0), "[0, 1000000]"),
        ("decay_rate", d(f64::NAN), "finite"),
        ("decay_rate", d(f64::INFINITY), "finite"),
        ("decay_rate", d(2.0e6), "[0, 1000000]"),
        (
            "advection.angular_velocity",
            Some(ParamValue::DoubleArray(vec![1.0, 2.0])),
            "exactly 3 elements",
        ),
        (
            "advection.angular_velocity",
            Some(ParamValue::DoubleArray(vec![0.0, f64::INFINITY, 0.0])),
            "angular_velocity[1]",
        ),
        (
            "advection.type",
            Some(ParamValue::String("spin".into())),
            "none, rigid, swirl",
        ),
        ("rate_hz", d(0.0), "[0.1, 1000]"),
        (
            "scene",
            Some(ParamValue::String("x.yaml".into())),
            "read-only",
        ),
        ("nope", d(1.0), "not declared"),
        ("kappa", None, "cannot be undeclared"),
        (
            "publish.every_n_ticks",
            Some(ParamValue::Integer(0)),
            "[1, 1000000]",
        ),
    ];
    for (name, value, needle) in cases {
        let r = s.set(&[(name.to_owned(), value.clone())]);
        let reason = r[0].as_ref().unwrap_err();
        assert!(reason.contains(needle), "{name} {value:?}: {reason}");
    }
    assert!(s.changes_since(&before).is_empty());
}

/// `decay_rate`: a valid run-time value is taken (and reaches the physics both runners apply).
#[test]
fn a_valid_decay_rate_is_set_and_reaches_the_physics() {
    let mut s = store();
    assert_eq!(s.double("decay_rate"), 0.0);
    let r = s.set(&[("decay_rate".into(), d(2.5))]);
    assert!(r[0].is_ok(), "{r:?}");
    assert_eq!(s.double("decay_rate"), 2.5);
    assert_eq!(Physics::from_store(&s).decay_rate, 2.5);
    let r = s.set(&[("decay_rate".into(), d(1.0e6))]);
    assert!(r[0].is_ok(), "the upper limit itself: {r:?}");
}

#[test]
fn set_is_per_parameter_and_atomic_is_all_or_nothing() {
    let mut s = store();
    let r = s.set(&[("kappa".into(), d(0.01)), ("rate_hz".into(), d(-5.0))]);
    assert!(r[0].is_ok() && r[1].is_err());
    assert_eq!(s.double("kappa"), 0.01);
    assert_eq!(s.double("rate_hz"), 30.0);

    let e = s
        .set_atomically(&[("kappa".into(), d(0.02)), ("rate_hz".into(), d(-5.0))])
        .unwrap_err();
    assert!(e.contains("rate_hz"), "{e}");
    assert_eq!(s.double("kappa"), 0.01, "atomic set must change nothing");

    let changes = s
        .set_atomically(&[("kappa".into(), d(0.02)), ("rate_hz".into(), d(10.0))])
        .unwrap();
    assert_eq!(changes.len(), 2);
    assert_eq!(changes[0].1, ParamValue::Double(0.01));
    assert_eq!(s.double("kappa"), 0.02);
    assert_eq!(s.double("rate_hz"), 10.0);
}

#[test]
fn initial_values_may_set_read_only_but_are_checked() {
    let mut s = store();
    s.set_initial(
        "scene",
        ParamValue::String("config/scenes/bucket.yaml".into()),
    )
    .unwrap();
    assert!(s.set_initial("kappa", ParamValue::Integer(1)).is_err());
    let unknown = s
        .apply_overrides(&[ParamOverride {
            name: "bogus".into(),
            value: ParamValue::Bool(true),
        }])
        .unwrap();
    assert_eq!(unknown, ["bogus"]);
}

#[test]
fn solver_parameters_round_trip_every_preset() {
    let mut s = store();
    for name in PRESETS {
        let preset = Settings::preset(name).unwrap();
        s.set_initial("accuracy", ParamValue::String(name.into()))
            .unwrap();
        set_solver_initial(&mut s, &preset).unwrap();
        assert_eq!(solver_settings(&s), preset, "{name}");
    }
    // The declared defaults are the default settings.
    assert_eq!(solver_settings(&store()), Settings::default());
}

#[test]
fn a_preset_change_sets_the_finer_settings_and_reports_them() {
    let mut s = store();
    let r = s.set(&[(
        "accuracy".into(),
        Some(ParamValue::String("precise".into())),
    )]);
    let changes = r[0].as_ref().unwrap();
    let names: Vec<&str> = changes.iter().map(|c| c.0.as_str()).collect();
    // accuracy itself, then what differs from balanced: gamma and the integration.
    assert_eq!(names, ["accuracy", "solver.gamma", "solver.integration"]);
    assert_eq!(s.double("solver.gamma"), 1.2);
    assert_eq!(solver_settings(&s), Settings::preset("precise").unwrap());
    // A finer value set after the preset (same request, later) wins.
    let r = s.set(&[
        ("accuracy".into(), Some(ParamValue::String("draft".into()))),
        ("solver.gamma".into(), d(2.5)),
    ]);
    assert!(r.iter().all(Result::is_ok));
    assert_eq!(s.double("solver.gamma"), 2.5);
    assert_eq!(s.double("solver.max_displacement"), 1.0, "draft's");
    // Setting the preset in use changes nothing else (fine-tuning is kept).
    let r = s.set(&[("accuracy".into(), Some(ParamValue::String("draft".into())))]);
    assert_eq!(r[0].as_ref().unwrap().len(), 1);
    assert_eq!(s.double("solver.gamma"), 2.5);
    let before = store();
    let names: Vec<String> = s.changes_since(&before).into_iter().map(|c| c.0).collect();
    assert!(names.contains(&"accuracy".to_string()) && names.contains(&"solver.gamma".into()));
    assert!(!names.contains(&"kappa".to_string()));
}

#[test]
fn solver_values_are_checked_and_atomic() {
    let mut s = store();
    let cases: Vec<(&str, Option<ParamValue>, &str)> = vec![
        ("solver.dt_factor", d(-0.1), "[0.0001, 10]"),
        ("solver.dt_factor", d(f64::INFINITY), "finite"),
        ("solver.gamma", d(0.0), "[0.1, 20]"),
        ("solver.neighbor_tolerance", d(1.0), "[0.000000000001, 0.5]"),
        (
            "solver.scheme",
            Some(ParamValue::String("consistent".into())),
            "lumped, lumped_floor",
        ),
        ("solver.threads", Some(ParamValue::Integer(2)), "read-only"),
    ];
    for (name, value, needle) in cases {
        let r = s.set(&[(name.to_owned(), value.clone())]);
        let reason = r[0].as_ref().unwrap_err();
        assert!(reason.contains(needle), "{name} {value:?}: {reason}");
    }
    assert_eq!(solver_settings(&s), Settings::default());
    let e = s
        .set_atomically(&[
            (
                "accuracy".into(),
                Some(ParamValue::String("precise".into())),
            ),
            ("solver.courant".into(), d(100.0)),
        ])
        .unwrap_err();
    assert!(e.contains("solver.courant"), "{e}");
    assert_eq!(s.string("accuracy"), "balanced", "nothing changed");
    assert_eq!(solver_settings(&s), Settings::default());
}

#[test]
fn list_like_rclcpp() {
    let s = store();
    let (names, prefixes) = s.list(&[], 0);
    assert_eq!(names.len(), declarations().len());
    assert!(prefixes.contains(&"advection".to_string()));
    let (names, _) = s.list(&[], 1);
    assert!(names.contains(&"kappa".to_string()));
    assert!(!names.iter().any(|n| n.contains('.')));
    let (names, prefixes) = s.list(&["advection".into()], 0);
    assert_eq!(
        names,
        [
            "advection.amplitude",
            "advection.angular_velocity",
            "advection.center",
            "advection.period",
            "advection.scale",
            "advection.type",
            "advection.velocity"
        ]
    );
    assert_eq!(prefixes, ["advection"]);
}

/// Every declaration states its unit in its description, in brackets, and its constraints in
/// words; the physics parameters are exactly those the headless runner applies.
#[test]
fn declarations_are_complete() {
    for s in declarations() {
        if !s.unit.is_empty() {
            assert!(
                s.description.contains(&format!("[{}]", s.unit)),
                "{}: unit [{}] not in '{}'",
                s.name,
                s.unit,
                s.description
            );
        }
        assert!(s.check(&s.default).is_ok(), "{}: default refused", s.name);
        if s.ty == ParamType::String {
            assert!(s.constraints().contains("bytes"), "{}", s.name);
        }
        let physics = s.name == "kappa"
            || s.name == "decay_rate"
            || s.name == "accuracy"
            || s.name.starts_with("advection.")
            || s.name.starts_with("solver.");
        assert_eq!(s.runners == Runners::Both, physics, "{}", s.name);
    }
}

/// The README's parameter list is the declarations: the same names, and for each the declared
/// type, default (where the README states a literal one) and read-only flag.
#[test]
fn readme_lists_the_declared_parameters() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("README.md");
    let section = readme
        .split("### Parameters")
        .nth(1)
        .and_then(|s| s.split("\n#").next())
        .expect("a Parameters section");
    let mut listed = std::collections::BTreeMap::new();
    for line in section.lines().filter(|l| l.starts_with("* `")) {
        // "* `a`, `b` (type, default X, read-only) - meaning"
        let (names, rest) = line[2..].split_once(" (").expect(line);
        let attrs = rest.split_once(')').expect(line).0;
        for n in names.split(", ") {
            listed.insert(n.trim_matches('`').to_owned(), attrs.to_owned());
        }
    }
    let specs = declarations();
    let declared: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    let names: Vec<&str> = listed.keys().map(String::as_str).collect();
    let mut sorted = declared.clone();
    sorted.sort_unstable();
    assert_eq!(names, sorted, "README parameter names vs declarations");
    for s in &specs {
        let attrs = &listed[&s.name];
        let ty = match &s.default {
            ParamValue::DoubleArray(a) => format!("double[{}]", a.len()),
            v => v.type_name().to_owned(),
        };
        assert!(
            attrs.starts_with(&ty),
            "{}: README says ({attrs}), declared {ty}",
            s.name
        );
        assert_eq!(
            attrs.contains("read-only"),
            s.read_only,
            "{}: ({attrs})",
            s.name
        );
        let default = attrs
            .split_once("default")
            .map(|(_, d)| d.trim_start_matches(':').trim())
            .map(|d| d.split(',').next().unwrap_or(d).trim().trim_matches('`'));
        if let Some(d) = default
            && !d.starts_with("the scene")
        {
            let want = match &s.default {
                ParamValue::Double(v) => d.parse::<f64>().ok() == Some(*v),
                ParamValue::Integer(v) => d.parse::<i64>().ok() == Some(*v),
                ParamValue::Bool(v) => d.parse::<bool>().ok() == Some(*v),
                ParamValue::String(v) => d == v,
                ParamValue::DoubleArray(v) => d.starts_with('[') && v.iter().all(|x| *x == 0.0),
                _ => true,
            };
            assert!(
                want,
                "{}: README default '{d}', declared {}",
                s.name, s.default
            );
        }
    }
}

/// A set the solver would refuse for the scene is refused before it is
/// answered (main answered it successful and only printed the solver's refusal), and nothing
/// changes; the same value is taken on a 3-D scene.
#[test]
fn a_set_is_checked_against_the_scene() {
    let mut s = store();
    s.set_context(SceneContext {
        dimension: 2,
        node_count: Some(100),
    });
    s.set(&[(
        "advection.type".into(),
        Some(ParamValue::String("rigid".into())),
    )])[0]
        .as_ref()
        .unwrap();
    let before = s.clone();
    for (name, value, needle) in [
        (
            "advection.velocity",
            vec![0.0, 0.0, 1.0],
            "a 2-D scene takes 2 components",
        ),
        ("advection.center", vec![0.0, 0.0, 1.0], "2-D"),
        ("advection.angular_velocity", vec![1.0, 0.0, 0.0], "z"),
    ] {
        let v = Some(ParamValue::DoubleArray(value));
        let r = s.set(&[(name.into(), v.clone())]);
        let e = r[0].as_ref().unwrap_err();
        assert!(e.contains(needle) && e.contains("advection"), "{name}: {e}");
        let e = s.set_atomically(&[(name.into(), v.clone())]).unwrap_err();
        assert!(e.contains(needle), "{name}: {e}");
        assert!(s.changes_since(&before).is_empty(), "{name}");
        let mut three = before.clone();
        three.set_context(SceneContext {
            dimension: 3,
            node_count: Some(100),
        });
        assert!(three.set(&[(name.into(), v)])[0].is_ok(), "{name} in 3-D");
    }
    // Atomic sets are checked as a whole: a field type and a value it needs together.
    let changes = s
        .set_atomically(&[
            (
                "advection.velocity".into(),
                Some(ParamValue::DoubleArray(vec![0.0, 0.0, 1.0])),
            ),
            (
                "advection.type".into(),
                Some(ParamValue::String("none".into())),
            ),
        ])
        .unwrap();
    assert_eq!(changes.len(), 2);
    // A kappa for a scene too small to diffuse (the solver's D + 1 nodes).
    let mut tiny = store();
    tiny.set_context(SceneContext {
        dimension: 3,
        node_count: Some(3),
    });
    let e = tiny.set(&[("kappa".into(), d(0.5))])[0]
        .clone()
        .unwrap_err();
    assert!(e.contains("at least 4"), "{e}");
}

/// A scene's physics written into the store reads back as the same physics (both fields), and
/// the field maps onto the solver's in 2-D and 3-D.
#[test]
fn physics_round_trips_through_the_store() {
    for advection in [
        Field::None,
        Field::Rigid {
            angular_velocity: [0.0, 0.0, 3.0],
            center: [0.5, -0.5, 0.0],
            velocity: [1.0, 2.0, 0.0],
        },
        Field::Swirl {
            period: 4.0,
            amplitude: 0.5,
            center: [0.5, 0.5, 0.0],
            scale: 2.0,
        },
    ] {
        let p = Physics {
            kappa: 0.25,
            decay_rate: 0.5,
            advection,
            accuracy: "precise".into(),
            solver: Settings::preset("precise").unwrap(),
        };
        let mut s = store();
        p.write_initial(&mut s).unwrap();
        assert_eq!(Physics::from_store(&s), p);
        for dimension in [2, 3] {
            p.check(&SceneContext {
                dimension,
                node_count: None,
            })
            .unwrap();
        }
        assert_eq!(
            p.advection.to_solver::<2>().unwrap().kind(),
            p.advection.kind()
        );
    }
}
