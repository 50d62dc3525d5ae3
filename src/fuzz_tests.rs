//! Fuzzing what strangers control, on the stable toolchain (proptest): the CDR decoders of every
//! service request type (any DDS peer), the scene parser (`~/load_scene`), the parameter-file
//! parser and the ROS-argument parser (whoever starts the node). Each input must give a value
//! or an error: no panic, no hang (each case is one call that returns), and no allocation above
//! a stated bound, measured by a counting global allocator (this test binary only).
//!
//! Bounded runs are part of the test command ([`cases`]: 256 per target); set
//! `OTM_FUZZ_CASES=100000` for a long run (`cargo test --release --lib fuzz_tests`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

use proptest::prelude::*;

/// Counts the bytes live and their peak, per thread (each test runs on its own thread).
struct Counting;

thread_local! {
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

#[allow(unsafe_code)] // the counting global allocator
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let _ = LIVE.try_with(|l| {
                let v = l.get() + layout.size();
                l.set(v);
                let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
            });
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        let _ = LIVE.try_with(|l| l.set(l.get().saturating_sub(layout.size())));
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The peak of bytes allocated (above what was live before) while `f` runs, on this thread.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(|l| l.get());
    PEAK.with(|p| p.set(base));
    let out = f();
    (out, PEAK.with(|p| p.get()) - base)
}

/// Cases per target: 256, or `OTM_FUZZ_CASES`.
fn cases() -> u32 {
    std::env::var("OTM_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

/// The allocation bound of a decode of `n` input bytes \[bytes\]: 64 bytes per input byte (a
/// string or element header of 4 bytes decodes to a 24-byte `String` plus its bytes; a
/// `ParameterValue` of ~40 wire bytes is ~250 bytes in memory) plus 64 KiB. A length field that
/// claims 2^31 elements must not allocate for them.
fn decode_bound(n: usize) -> usize {
    64 * n + 64 * 1024
}

/// The allocation bound of parsing `n` bytes of YAML or arguments \[bytes\]: 1 KiB per input
/// byte plus 16 MiB (the YAML parser's event and node structures are far larger than the text,
/// and an alias bomb expands until the parser's budget stops it: 13.8 MB measured with
/// `config::scene_file::yaml_options`, 67 MB with serde-saphyr's default budget).
fn parse_bound(n: usize) -> usize {
    1024 * n + (16 << 20)
}

mod cdr {
    use super::*;
    use crate::msgs::rcl_srv::*;
    use crate::msgs::sim_srv::*;
    use crate::ros::service::fuzz_decode;

    /// Valid request bodies to mutate: each type's CDR, after a Cyclone header or not.
    fn seeds() -> Vec<Vec<u8>> {
        use crate::msgs::{Parameter, ParameterValue};
        let cdr = |v: &dyn erased::Ser| v.bytes();
        let names = vec!["kappa".to_string(), "advection.center".into()];
        let param = Parameter {
            name: "kappa".into(),
            value: ParameterValue {
                type_: 3,
                double_value: 0.5,
                ..ParameterValue::default()
            },
        };
        let bodies: Vec<Vec<u8>> = vec![
            cdr(&GetParametersRequest {
                names: names.clone(),
            }),
            cdr(&DescribeParametersRequest {
                names: names.clone(),
            }),
            cdr(&GetParameterTypesRequest { names }),
            cdr(&ListParametersRequest {
                prefixes: vec!["solver".into()],
                depth: 0,
            }),
            cdr(&SetParametersRequest {
                parameters: vec![param.clone()],
            }),
            cdr(&SetParametersAtomicallyRequest {
                parameters: vec![param],
            }),
            cdr(&EmptyRequest::default()),
            cdr(&SetSimulationStateRequest {
                state: SimulationState { state: 2 },
            }),
            cdr(&ResetSimulationRequest { scope: 255 }),
            cdr(&StepSimulationRequest { steps: 3 }),
            cdr(&LoadSceneRequest {
                scene: "config/scenes/disc_2d.yaml".into(),
            }),
        ];
        let mut out = Vec::new();
        for b in bodies {
            let mut h = vec![7u8; 8];
            h.extend_from_slice(&1i64.to_le_bytes());
            h.extend_from_slice(&b);
            out.push(b);
            out.push(h);
        }
        out
    }

    /// Serialises any request for the seeds.
    mod erased {
        pub trait Ser {
            fn bytes(&self) -> Vec<u8>;
        }
        impl<T: serde::Serialize> Ser for T {
            fn bytes(&self) -> Vec<u8> {
                let mut out = Vec::new();
                rustdds::serialization::to_writer_with_rep_id(
                    &mut out,
                    self,
                    rustdds::RepresentationIdentifier::CDR_LE,
                )
                .expect("serialises");
                out
            }
        }
    }

    /// Decodes `bytes` as every request type; returns the largest allocation peak.
    fn decode_all(bytes: &[u8]) -> usize {
        let mut worst = 0;
        macro_rules! each {
            ($($t:ty),*) => {$(
                let (_, peak) = peak_during(|| fuzz_decode::<$t>(bytes));
                worst = worst.max(peak);
            )*};
        }
        each!(
            GetParametersRequest,
            DescribeParametersRequest,
            GetParameterTypesRequest,
            ListParametersRequest,
            SetParametersRequest,
            SetParametersAtomicallyRequest,
            EmptyRequest,
            SetSimulationStateRequest,
            ResetSimulationRequest,
            StepSimulationRequest,
            LoadSceneRequest
        );
        worst
    }

    /// Mutations of a valid body: overwrite bytes, cut, or splice in a huge length field.
    fn mutated() -> impl Strategy<Value = Vec<u8>> {
        let seeds = seeds();
        (
            0..seeds.len(),
            proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
            any::<usize>(),
            any::<Option<(usize, u32)>>(),
        )
            .prop_map(move |(i, writes, cut, length)| {
                let mut b = seeds[i].clone();
                for (at, v) in writes {
                    let n = b.len();
                    b[at % n] = v;
                }
                if let Some((at, len)) = length {
                    let at = (at % b.len()) & !3;
                    if at + 4 <= b.len() {
                        b[at..at + 4].copy_from_slice(&len.to_le_bytes());
                    }
                }
                let keep = cut % (b.len() + 1);
                b.truncate(keep.max(b.len() / 2));
                b
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(cases()))]

        #[test]
        fn random_bytes_decode_or_fail_within_the_bound(
            bytes in proptest::collection::vec(any::<u8>(), 0..512)
        ) {
            let peak = decode_all(&bytes);
            prop_assert!(peak <= decode_bound(bytes.len()), "{peak} bytes for {}", bytes.len());
        }

        #[test]
        fn mutated_requests_decode_or_fail_within_the_bound(bytes in mutated()) {
            let peak = decode_all(&bytes);
            prop_assert!(peak <= decode_bound(bytes.len()), "{peak} bytes for {}", bytes.len());
        }
    }

    /// Length fields that claim 2^31 - 1 strings or parameters, with nothing after them.
    #[test]
    fn huge_length_fields_allocate_nothing_for_them() {
        for header in [false, true] {
            for count in [0x7FFF_FFFFu32, u32::MAX, 1 << 20] {
                let mut b = Vec::new();
                if header {
                    b.extend_from_slice(&[7u8; 16]);
                }
                b.extend_from_slice(&count.to_le_bytes());
                b.extend_from_slice(&[5, 0, 0, 0, b'a', b'b']);
                let peak = decode_all(&b);
                assert!(peak <= decode_bound(b.len()), "{peak} for count {count}");
            }
        }
    }
}

mod text {
    use super::*;
    use crate::config::params_file::{ParamsFile, parse_override};
    use crate::config::ros_args::RosArgs;
    use crate::config::scene::Scene;

    fn scene_seeds() -> Vec<String> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes");
        let mut v: Vec<String> = std::fs::read_dir(&dir)
            .map(|r| {
                r.filter_map(|e| e.ok())
                    .filter(|e| e.path().extension().is_some_and(|x| x == "yaml"))
                    .filter_map(|e| std::fs::read_to_string(e.path()).ok())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        assert!(!v.is_empty(), "no scenes in {}", dir.display());
        // The scene keys no shipped scene uses: a seed with each, to be mutated too.
        let with_decay = format!("{}\ndecay_rate: 0.5\n", v[0].trim_end());
        v.push(with_decay);
        v
    }

    /// A seed text with a few lines dropped, duplicated or edited, and random bytes spliced in.
    fn mutated(seeds: Vec<String>) -> impl Strategy<Value = String> {
        (
            0..seeds.len(),
            proptest::collection::vec(
                (any::<usize>(), 0u8..4, "[ -~\t:\\[\\]{}&*!|>'\"#-]{0,12}"),
                0..6,
            ),
        )
            .prop_map(move |(i, edits)| {
                let mut lines: Vec<String> = seeds[i].lines().map(str::to_owned).collect();
                for (at, op, text) in edits {
                    if lines.is_empty() {
                        lines.push(text);
                        continue;
                    }
                    let at = at % lines.len();
                    match op {
                        0 => {
                            lines.remove(at);
                        }
                        1 => {
                            let l = lines[at].clone();
                            lines.insert(at, l);
                        }
                        2 => lines[at].push_str(&text),
                        _ => lines.insert(at, text),
                    }
                }
                lines.join("\n")
            })
    }

    fn parse_scene(text: &str) -> usize {
        let (_, peak) =
            peak_during(|| Scene::from_str(text, PathBuf::from("fuzz.yaml")).map(|_| ()));
        peak
    }

    fn parse_params(text: &str) -> usize {
        let (_, peak) = peak_during(|| ParamsFile::parse(text, Path::new("fuzz.yaml")).map(|_| ()));
        peak
    }

    const PARAMS_SEED: &str = "otm_sim:\n  ros__parameters:\n    kappa: 0.01\n    frame_id: map\n    advection:\n      type: rigid\n      angular_velocity: [0.0, 0.0, 4.0]\n/**:\n  ros__parameters:\n    rate_hz: 30.0\n";

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(cases()))]

        #[test]
        fn scene_text_parses_or_fails_within_the_bound(text in mutated(scene_seeds())) {
            let peak = parse_scene(&text);
            prop_assert!(peak <= parse_bound(text.len()), "{peak} bytes for {}", text.len());
        }

        #[test]
        fn random_text_as_a_scene_or_a_parameter_file(text in "\\PC{0,400}") {
            let peak = parse_scene(&text).max(parse_params(&text));
            prop_assert!(peak <= parse_bound(text.len()), "{peak} bytes for {}", text.len());
        }

        #[test]
        fn parameter_files_parse_or_fail_within_the_bound(
            text in mutated(vec![PARAMS_SEED.to_string()])
        ) {
            let peak = parse_params(&text);
            prop_assert!(peak <= parse_bound(text.len()), "{peak} bytes for {}", text.len());
        }

        #[test]
        fn ros_arguments_parse_or_fail_within_the_bound(
            args in proptest::collection::vec(
                prop_oneof![
                    Just("--ros-args".to_string()),
                    Just("-p".to_string()),
                    Just("-r".to_string()),
                    Just("--params-file".to_string()),
                    Just("--".to_string()),
                    Just("--log-level".to_string()),
                    "[a-z_.:=/~\\[\\], 0-9'\"-]{0,24}",
                    "\\PC{0,16}",
                ],
                0..12,
            )
        ) {
            let n: usize = args.iter().map(|a| a.len() + 8).sum();
            let ((), peak) = peak_during(|| {
                let _ = RosArgs::split(args.iter().cloned());
                for a in &args {
                    let _ = parse_override(a);
                }
            });
            prop_assert!(peak <= parse_bound(n), "{peak} bytes for {n}");
        }
    }

    /// YAML aliases that expand exponentially ("billion laughs"): refused or bounded, not
    /// expanded into gigabytes.
    #[test]
    fn alias_bombs_are_bounded() {
        let mut text = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..10 {
            let prev = format!("*a{}", i - 1);
            text.push_str(&format!("a{i}: &a{i} [{}]\n", vec![prev; 10].join(", ")));
        }
        let scene = format!("name: bomb\n{text}");
        let peak = parse_scene(&scene).max(parse_params(&text));
        eprintln!("alias bomb: peak {peak} bytes");
        // The budget (config::scene_file::yaml_options) stops the expansion early.
        assert!(peak <= parse_bound(scene.len()), "{peak} bytes");
    }
}
