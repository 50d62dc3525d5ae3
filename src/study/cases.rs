//! The study's data: its meshes and the cases of the sweep (one knob at a time around
//! `Settings::default`, the presets on the paper meshes).

use crate::mesh::{BallMesh, PaperSize};
use crate::solver::{Scheme, Settings};

/// A named mesh of the study.
#[derive(Clone, Copy, Debug)]
pub struct MeshChoice {
    /// Short name (coarse, medium, fine, u0.25, ...).
    pub name: &'static str,
    /// The mesh.
    pub kind: BallMesh,
}

pub(super) const COARSE: MeshChoice = MeshChoice {
    name: "coarse",
    kind: BallMesh::Paper(PaperSize::Coarse),
};
pub(super) const MEDIUM: MeshChoice = MeshChoice {
    name: "medium",
    kind: BallMesh::Paper(PaperSize::Medium),
};
pub(super) const FINE: MeshChoice = MeshChoice {
    name: "fine",
    kind: BallMesh::Paper(PaperSize::Fine),
};

/// One run of the sweep.
#[derive(Clone, Debug)]
pub struct Case {
    /// The knob varied ("mesh", "c", "gamma", ...).
    pub knob: String,
    /// Its value, as text.
    pub value: String,
    /// The mesh.
    pub mesh: MeshChoice,
    /// The settings.
    pub settings: Settings,
}

/// The sweep: one knob at a time around the defaults (medium mesh), and the presets.
pub fn cases(quick: bool, threads: usize) -> Vec<Case> {
    let base = Settings {
        threads,
        ..Settings::default()
    };
    let mut v = Vec::new();
    let mut push = |knob: &str, value: String, mesh: MeshChoice, settings: Settings| {
        v.push(Case {
            knob: knob.into(),
            value,
            mesh,
            settings,
        })
    };
    if quick {
        for c in [0.25, 1.0] {
            push(
                "c",
                format!("{c}"),
                COARSE,
                Settings {
                    dt_factor: c,
                    ..base.clone()
                },
            );
        }
        push(
            "scheme",
            "floor=0.1".into(),
            COARSE,
            Settings {
                scheme: Scheme::LumpedFloor { floor: 0.1 },
                ..base.clone()
            },
        );
        return v;
    }
    let meshes = [
        COARSE,
        MEDIUM,
        FINE,
        MeshChoice {
            name: "u0.25",
            kind: BallMesh::Uniform { spacing: 0.25 },
        },
        MeshChoice {
            name: "u0.18",
            kind: BallMesh::Uniform { spacing: 0.18 },
        },
        MeshChoice {
            name: "u0.14",
            kind: BallMesh::Uniform { spacing: 0.14 },
        },
    ];
    for m in meshes {
        push("mesh", m.name.into(), m, base.clone());
    }
    for c in [0.05, 0.1, 0.25, 0.5, 1.0, 2.0] {
        push(
            "c",
            format!("{c}"),
            MEDIUM,
            Settings {
                dt_factor: c,
                ..base.clone()
            },
        );
    }
    for md in [0.125, 0.25, 0.5, 1.0, 2.0] {
        push(
            "max_displacement",
            format!("{md}"),
            MEDIUM,
            Settings {
                max_displacement: md,
                ..base.clone()
            },
        );
    }
    for g in [0.8, 1.2, 1.8, 2.5, 4.0] {
        push(
            "gamma",
            format!("{g}"),
            MEDIUM,
            Settings {
                gamma: g,
                ..base.clone()
            },
        );
    }
    for tol in [1e-3, 1e-4, 1e-6, 1e-8, 1e-10] {
        push(
            "neighbor_tolerance",
            format!("{tol:e}"),
            MEDIUM,
            Settings {
                neighbor_tolerance: tol,
                ..base.clone()
            },
        );
    }
    for rb in [0.0, 0.02, 0.05, 0.2, 0.5] {
        push(
            "rebuild_tolerance",
            format!("{rb}"),
            MEDIUM,
            Settings {
                rebuild_tolerance: rb,
                ..base.clone()
            },
        );
    }
    for (name, sch) in [
        ("lumped", Scheme::Lumped),
        ("floor=0.03", Scheme::LumpedFloor { floor: 0.03 }),
        ("floor=0.1", Scheme::LumpedFloor { floor: 0.1 }),
        ("floor=0.3", Scheme::LumpedFloor { floor: 0.3 }),
        ("floor=1", Scheme::LumpedFloor { floor: 1.0 }),
    ] {
        push(
            "scheme",
            name.into(),
            MEDIUM,
            Settings {
                scheme: sch,
                ..base.clone()
            },
        );
    }
    // Combinations of the best single knobs, candidates for the presets.
    let u018 = MeshChoice {
        name: "u0.18",
        kind: BallMesh::Uniform { spacing: 0.18 },
    };
    for (name, mesh, gamma, floor, md) in [
        ("g1.2+floor0.1", MEDIUM, 1.2, Some(0.1), 0.5),
        ("g1.2+floor0.3", MEDIUM, 1.2, Some(0.3), 0.5),
        ("g1.2+floor0.3+md0.25", MEDIUM, 1.2, Some(0.3), 0.25),
        ("g1.2+floor0.1", FINE, 1.2, Some(0.1), 0.5),
        ("g1.2+floor0.3", FINE, 1.2, Some(0.3), 0.5),
        ("g1.2", u018, 1.2, None, 0.5),
        ("g1.2+floor0.1", u018, 1.2, Some(0.1), 0.5),
    ] {
        push(
            "combo",
            name.into(),
            mesh,
            Settings {
                gamma,
                scheme: floor.map_or(Scheme::Lumped, |f| Scheme::LumpedFloor { floor: f }),
                max_displacement: md,
                ..base.clone()
            },
        );
    }
    // The draft candidate: the cheap ends of the knobs that cost no accuracy.
    for m in [COARSE, MEDIUM, FINE] {
        push(
            "combo",
            "md1+tol1e-4+rb0.3".into(),
            m,
            Settings {
                max_displacement: 1.0,
                neighbor_tolerance: 1e-4,
                rebuild_tolerance: 0.3,
                ..base.clone()
            },
        );
    }
    for m in [COARSE, MEDIUM, FINE] {
        for p in crate::solver::PRESETS {
            if let Some(s) = Settings::preset(p) {
                push("preset", p.into(), m, Settings { threads, ..s });
            }
        }
    }
    v
}
