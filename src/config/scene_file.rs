//! Reading scene files that strangers name (`~/load_scene` takes a path from any DDS peer):
//! only regular files, never more than [`MAX_SCENE_BYTES`], only under the allowed scene
//! directories ([`SceneDirs`]), and errors that never quote what a file holds.
//!
//! - A FIFO, a socket or a device (`/dev/zero`) is refused before a byte is read: the file is
//!   opened with `O_NONBLOCK` (opening a FIFO with no writer would otherwise block forever) and
//!   `fstat`ed; only a regular file is read, and only up to the limit, whatever `fstat` said (a
//!   file that grows while it is read is cut at the limit and refused).
//! - [`SceneDirs::resolve`] canonicalises the path (symbolic links and `..` resolved) and
//!   accepts it only inside an allowed directory and with a `.yaml` / `.yml` name.
//! - [`remote_message`] is the text a remote caller gets: the YAML parser's message with every
//!   quoted fragment removed (serde's messages quote the offending scalar: the first line of
//!   `/etc/shadow` would be one).

use std::fs::File;
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use super::scene::SceneError;

/// The largest scene file read \[bytes\] (1 MiB; the largest scene here is under 2 KiB).
pub const MAX_SCENE_BYTES: u64 = 1 << 20;

/// The environment variable that adds scene directories for `~/load_scene` (`:`-separated, as
/// `PATH`).
pub const SCENE_DIRS_ENV: &str = "OTM_SCENE_DIRS";

fn io(kind: std::io::ErrorKind, msg: String) -> std::io::Error {
    std::io::Error::new(kind, msg)
}

/// What kind of non-regular file `t` is, for an error.
fn kind_name(t: &std::fs::FileType) -> &'static str {
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else {
        "not a regular file"
    }
}

/// Reads `path` as UTF-8 text: a regular file of at most `limit` bytes, opened without
/// blocking. The errors name the problem, never the content.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC | libc::O_NOCTTY)
        .open(path)?;
    let meta = file.metadata()?;
    let t = meta.file_type();
    if !t.is_file() {
        return Err(io(
            std::io::ErrorKind::InvalidInput,
            format!("{} (only regular files are read)", kind_name(&t)),
        ));
    }
    if meta.len() > limit {
        return Err(io(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} bytes, above the limit of {limit} bytes for this file",
                meta.len()
            ),
        ));
    }
    read_capped(file, limit)
}

/// Reads a file that the person starting the process named on the command line
/// (`--params-file`): a regular file as [`read_limited`], or a pipe or character device read to
/// its end (`--params-file <(...)`, `--params-file /dev/stdin`, as rcl reads them), at most
/// `limit` bytes either way. Only files that strangers name ([`SceneDirs`], `~/load_scene`) keep
/// the regular-file rule. A directory or a socket is refused.
pub fn read_named(path: &Path, limit: u64) -> std::io::Result<String> {
    let t = std::fs::metadata(path)?.file_type();
    if t.is_fifo() || t.is_char_device() {
        return read_capped(File::open(path)?, limit);
    }
    if !t.is_file() {
        return Err(io(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} (a parameter file is a regular file, a pipe or /dev/stdin)",
                kind_name(&t)
            ),
        ));
    }
    read_limited(path, limit)
}

fn read_capped(file: File, limit: u64) -> std::io::Result<String> {
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(io(
            std::io::ErrorKind::InvalidInput,
            format!("grew past the limit of {limit} bytes while it was read"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        io(
            std::io::ErrorKind::InvalidData,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// The directories `~/load_scene` may read scene files from (canonical paths).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SceneDirs {
    dirs: Vec<PathBuf>,
}

impl SceneDirs {
    /// The allowed directories: each of `dirs` that exists (canonicalised; the others are
    /// dropped, nothing can be loaded from a directory that does not exist).
    pub fn new<P: AsRef<Path>>(dirs: impl IntoIterator<Item = P>) -> Self {
        let mut out: Vec<PathBuf> = Vec::new();
        for d in dirs {
            if let Ok(c) = std::fs::canonicalize(d.as_ref())
                && c.is_dir()
                && !out.contains(&c)
            {
                out.push(c);
            }
        }
        Self { dirs: out }
    }

    /// The node's default: `config/scenes` (in the working directory and in the source tree),
    /// the directory of the start-up scene, and every directory in `$OTM_SCENE_DIRS`.
    pub fn node_default(startup_scene: &Path) -> Self {
        let mut dirs: Vec<PathBuf> = vec![
            PathBuf::from("config/scenes"),
            Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes"),
        ];
        if let Ok(c) = std::fs::canonicalize(startup_scene)
            && let Some(parent) = c.parent()
        {
            dirs.push(parent.to_path_buf());
        }
        if let Some(v) = std::env::var_os(SCENE_DIRS_ENV) {
            dirs.extend(std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()));
        }
        Self::new(dirs)
    }

    /// The allowed directories.
    pub fn dirs(&self) -> &[PathBuf] {
        &self.dirs
    }

    /// The canonical path of `path` if it is a `.yaml` / `.yml` file inside an allowed
    /// directory (at any depth); otherwise why not, without saying whether the file exists
    /// outside them.
    pub fn resolve(&self, path: &str) -> Result<PathBuf, String> {
        let shown = shorten(path);
        let refuse = || {
            format!(
                "{shown}: not a scene file in an allowed scene directory (allowed: {}; add \
                 directories with {SCENE_DIRS_ENV})",
                self.list()
            )
        };
        if path.is_empty() || path.contains('\0') {
            return Err(format!("{shown}: not a file path"));
        }
        let ext_ok = |p: &Path| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"))
        };
        if !ext_ok(Path::new(path)) {
            return Err(refuse());
        }
        // Where the path would be if it were inside: refuse before looking at the file system
        // outside the allowed directories (no probing of what exists elsewhere).
        let canonical = match std::fs::canonicalize(path) {
            Ok(c) => c,
            Err(e) => {
                let parent_inside = Path::new(path)
                    .parent()
                    .and_then(|p| {
                        std::fs::canonicalize(if p.as_os_str().is_empty() {
                            Path::new(".")
                        } else {
                            p
                        })
                        .ok()
                    })
                    .is_some_and(|p| self.dirs.iter().any(|d| p.starts_with(d)));
                return Err(if parent_inside {
                    format!("{shown}: cannot read: {e}")
                } else {
                    refuse()
                });
            }
        };
        if !ext_ok(&canonical) || !self.dirs.iter().any(|d| canonical.starts_with(d)) {
            return Err(refuse());
        }
        Ok(canonical)
    }

    fn list(&self) -> String {
        if self.dirs.is_empty() {
            return "none".into();
        }
        self.dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A path for an error message: at most 200 characters (a 70,000-character path is not
/// echoed back whole).
pub fn shorten(path: &str) -> String {
    const MAX: usize = 200;
    if path.chars().count() <= MAX {
        return path.to_owned();
    }
    let head: String = path.chars().take(MAX).collect();
    format!("{head}... ({} characters)", path.chars().count())
}

/// Removes every quoted fragment (`` `...` ``, `"..."`, `'...'`) from a parser message: what the
/// YAML parser quotes is the file's content.
pub fn strip_quoted(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut chars = message.chars().peekable();
    while let Some(c) = chars.next() {
        if matches!(c, '`' | '"' | '\'') {
            // Skip to the matching close quote (or the end).
            for d in chars.by_ref() {
                if d == c {
                    break;
                }
            }
            out.push_str("<...>");
        } else {
            out.push(c);
        }
    }
    out
}

/// The YAML parser's options for scene and parameter files: serde-saphyr's defaults with a
/// budget sized for files of at most [`MAX_SCENE_BYTES`] (its defaults allow 1e6 events and
/// 64 MiB of scalars; an alias bomb then allocated 67 MB). Measured peak with these: see
/// `fuzz_tests::text::alias_bombs_are_bounded`.
pub fn yaml_options() -> serde_saphyr::Options {
    let mut budget = serde_saphyr::Budget::default();
    budget.max_events = 100_000;
    budget.max_nodes = 50_000;
    budget.max_aliases = 1_000;
    budget.max_total_scalar_bytes = 4 * MAX_SCENE_BYTES as usize;
    budget.max_recorded_anchor_bytes = 4 * MAX_SCENE_BYTES as usize;
    let mut options = serde_saphyr::Options::default();
    options.budget = Some(budget);
    options
}

/// The YAML parser's message with its bare type names explained: `invalid u8` (what saphyr says
/// for `dimension: 3` followed by a line indented under it, which YAML reads as part of the
/// value) names neither the expected kind of value nor the likely cause.
pub fn explain_parse(message: &str) -> String {
    const KINDS: [(&str, &str); 12] = [
        ("u8", "a whole number"),
        ("u16", "a whole number"),
        ("u32", "a whole number"),
        ("u64", "a whole number"),
        ("usize", "a whole number"),
        ("i32", "a whole number"),
        ("i64", "a whole number"),
        ("f32", "a number"),
        ("f64", "a number"),
        ("bool", "true or false"),
        ("string", "a string"),
        ("char", "a character"),
    ];
    let mut out = message.to_owned();
    for (ty, human) in KINDS {
        let bare = format!("invalid {ty}");
        let mut from = 0;
        while let Some(at) = out[from..].find(&bare).map(|i| i + from) {
            let end = at + bare.len();
            // Only the bare word (not `invalid u8x`, not already explained).
            let next = out[end..].chars().next();
            if next.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ' ') {
                from = end;
                continue;
            }
            let text = format!(
                "expected {human} ({ty}) here; if the next line is indented under this one, \
                 YAML read it as part of this value"
            );
            out.replace_range(at..end, &text);
            from = at + text.len();
        }
    }
    translate_yaml_policies(&out)
}

/// The YAML library's words for its policies, in ours: `duplicate mapping key: K, set
/// DuplicateKeyPolicy in Options if acceptable` becomes `duplicate key 'K'` and ``non-finite
/// float `.nan` rejected by the configured policy`` becomes `'.nan' is not a finite number`
/// (everywhere in the message, the source snippet's copy too).
fn translate_yaml_policies(message: &str) -> String {
    const DUP: &str = "duplicate mapping key: ";
    const DUP_END: &str = ", set DuplicateKeyPolicy in Options if acceptable";
    const NONFINITE: &str = "non-finite float `";
    const NONFINITE_END: &str = "` rejected by the configured policy";
    let mut out = message.to_owned();
    while let Some(at) = out.find(DUP) {
        let key_from = at + DUP.len();
        let Some(len) = out[key_from..].find(DUP_END) else {
            break;
        };
        let text = format!("duplicate key '{}'", &out[key_from..key_from + len]);
        out.replace_range(at..key_from + len + DUP_END.len(), &text);
    }
    while let Some(at) = out.find(NONFINITE) {
        let value_from = at + NONFINITE.len();
        let Some(len) = out[value_from..].find(NONFINITE_END) else {
            break;
        };
        let text = format!(
            "'{}' is not a finite number",
            &out[value_from..value_from + len]
        );
        out.replace_range(at..value_from + len + NONFINITE_END.len(), &text);
    }
    out
}

/// [`explain_parse`] for the file `path`: its snippet's `<input>` becomes the file's name.
pub fn explain_parse_in(message: &str, path: &Path) -> String {
    explain_parse(message).replace("<input>", &path.display().to_string())
}

/// The message a remote caller (`~/load_scene`) gets for a scene error: the path (shortened),
/// then what is wrong; a YAML syntax or type error keeps its position and kind but none of the
/// quoted text (serde quotes the offending content). Source snippets (lines of the file) are
/// dropped: only the first line of the parser's message is kept.
pub fn remote_message(e: &SceneError) -> String {
    match e {
        SceneError::Parse { path, message } => {
            let first = message.lines().next().unwrap_or("");
            format!(
                "{}: not a valid scene file: {}",
                shorten(&path.display().to_string()),
                strip_quoted(first)
            )
        }
        // Validation messages quote strings of the file too (`unknown preset 'x'`): dropped
        // as well; the key and the limit stay.
        other => {
            let s = other.to_string();
            match s.split_once(": ") {
                Some((p, rest)) => format!("{}: {}", shorten(p), strip_quoted(rest)),
                None => strip_quoted(&s),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("otm_scene_file_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A FIFO with no writer: refused at once (without O_NONBLOCK the open blocks forever;
    /// the test harness's timeout would catch it).
    #[test]
    #[allow(unsafe_code)] // test FFI: mkfifo
    fn a_fifo_is_refused_without_blocking() {
        let d = temp("fifo");
        let fifo = d.join("scene.yaml");
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes()).unwrap();
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let start = std::time::Instant::now();
        let e = read_limited(&fifo, MAX_SCENE_BYTES)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a FIFO"), "{e}");
        assert!(start.elapsed() < std::time::Duration::from_secs(5));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn devices_and_directories_are_refused() {
        let e = read_limited(Path::new("/dev/zero"), MAX_SCENE_BYTES)
            .unwrap_err()
            .to_string();
        assert!(e.contains("character device"), "{e}");
        let e = read_limited(Path::new("/tmp"), MAX_SCENE_BYTES)
            .unwrap_err()
            .to_string();
        assert!(e.contains("directory"), "{e}");
    }

    #[test]
    fn a_file_over_the_limit_is_refused_and_one_at_it_is_read() {
        let d = temp("limit");
        let f = d.join("big.yaml");
        std::fs::write(&f, vec![b'#'; 1001]).unwrap();
        let e = read_limited(&f, 1000).unwrap_err().to_string();
        assert!(e.contains("1001 bytes") && e.contains("1000 bytes"), "{e}");
        std::fs::write(&f, vec![b'#'; 1000]).unwrap();
        assert_eq!(read_limited(&f, 1000).unwrap().len(), 1000);
        // Binary content: refused as not UTF-8, the bytes not quoted.
        std::fs::write(&f, [b'a', 0xff, 0xfe]).unwrap();
        let e = read_limited(&f, 1000).unwrap_err().to_string();
        assert!(e.contains("not UTF-8") && e.contains("offset 1"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn only_yaml_files_inside_the_allowed_directories_resolve() {
        let d = temp("dirs");
        let inside = d.join("in");
        let outside = d.join("out");
        std::fs::create_dir_all(inside.join("sub")).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        for f in [
            inside.join("a.yaml"),
            inside.join("sub/b.yml"),
            inside.join("notes.txt"),
            outside.join("c.yaml"),
        ] {
            std::fs::write(&f, "name: x\n").unwrap();
        }
        std::os::unix::fs::symlink(outside.join("c.yaml"), inside.join("link.yaml")).unwrap();
        let dirs = SceneDirs::new([&inside]);
        let s = |p: PathBuf| p.display().to_string();
        assert!(dirs.resolve(&s(inside.join("a.yaml"))).is_ok());
        assert!(dirs.resolve(&s(inside.join("sub/b.yml"))).is_ok());
        assert!(dirs.resolve(&s(inside.join("sub/../a.yaml"))).is_ok());
        for bad in [
            outside.join("c.yaml"),
            inside.join("notes.txt"),
            inside.join("link.yaml"),
            inside.join("../out/c.yaml"),
            PathBuf::from("/etc/shadow"),
            PathBuf::from("/etc/passwd"),
        ] {
            let e = dirs.resolve(&s(bad.clone())).unwrap_err();
            assert!(e.contains("not a scene file in an allowed"), "{bad:?}: {e}");
        }
        // A missing file inside: "cannot read"; outside: the same refusal as for a file that
        // exists (no probing).
        let e = dirs.resolve(&s(inside.join("missing.yaml"))).unwrap_err();
        assert!(e.contains("cannot read"), "{e}");
        let e = dirs.resolve(&s(outside.join("missing.yaml"))).unwrap_err();
        assert!(e.contains("not a scene file in an allowed"), "{e}");
        // A long path is shortened in the message.
        let long = format!("/{}.yaml", "x".repeat(70_000));
        let e = dirs.resolve(&long).unwrap_err();
        assert!(
            e.len() < 1000 && e.contains("70006 characters"),
            "{}",
            e.len()
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// The parser quotes the offending content; the remote message must not.
    #[test]
    fn remote_messages_do_not_quote_the_file() {
        let secret = "root:$6$s3cr3tHash:19000:0:99999:7:::";
        let d = temp("quote");
        let f = d.join("shadow.yaml");
        std::fs::write(&f, format!("{secret}\ndaemon:*:19000:0:99999:7:::\n")).unwrap();
        let e = crate::config::scene::Scene::load(&f).unwrap_err();
        let m = remote_message(&e);
        assert!(!m.contains("s3cr3t") && !m.contains("daemon"), "{m}");
        assert!(
            m.contains("shadow.yaml") && m.contains("not a valid scene file"),
            "{m}"
        );
        std::fs::write(&f, format!("name: x\ndimension: \"{secret}\"\n")).unwrap();
        let m = remote_message(&crate::config::scene::Scene::load(&f).unwrap_err());
        assert!(!m.contains("s3cr3t"), "{m}");
        std::fs::write(&f, format!("name: x\n{secret}: 1\n")).unwrap();
        let m = remote_message(&crate::config::scene::Scene::load(&f).unwrap_err());
        assert!(!m.contains("s3cr3t"), "{m}");
        // A valid scene with a string value that validation rejects.
        let scene = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/disc_2d.yaml"),
        )
        .unwrap();
        let scene = scene.replace("accuracy: balanced", &format!("accuracy: \"{secret}\""));
        std::fs::write(&f, scene).unwrap();
        let e = crate::config::scene::Scene::load(&f).unwrap_err();
        let m = remote_message(&e);
        assert!(
            e.to_string().contains("s3cr3t") && !m.contains("s3cr3t"),
            "{m}"
        );
        assert!(
            m.contains("accuracy") && m.contains("expected draft"),
            "{m}"
        );
        std::fs::remove_dir_all(&d).unwrap();
        assert_eq!(
            strip_quoted("unknown field `x`, expected \"a\""),
            "unknown field <...>, expected <...>"
        );
    }

    /// An indentation error once read `invalid u8`: the message names the kind and the cause.
    #[test]
    fn an_indentation_error_names_the_kind_and_the_cause() {
        let e = crate::config::scene::Scene::from_str(
            "name: x\ndimension: 3\n  kappa: 1\n",
            PathBuf::from("indent.yaml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("expected a whole number (u8)") && e.contains("indented"),
            "{e}"
        );
        assert!(e.contains("line 2"), "{e}");
        assert_eq!(explain_parse("invalid u8x"), "invalid u8x");
    }

    /// The YAML library's policy words are translated, line and column kept.
    #[test]
    fn yaml_policy_errors_are_in_our_words() {
        let dup = "\
kappa: 1
kappa: 2
";
        let e = super::super::scene::Scene::from_str(dup, PathBuf::from("/s/dup.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/s/dup.yaml: "), "{e}");
        assert!(e.contains("line 2 column 1: duplicate key 'kappa'"), "{e}");
        assert!(e.contains("--> /s/dup.yaml:2:1"), "{e}");
        assert!(
            !e.contains("DuplicateKeyPolicy") && !e.contains("<input>"),
            "{e}"
        );
        let nan = "otm_sim:\n  ros__parameters:\n    kappa: .nan\n";
        let e = super::super::params_file::ParamsFile::parse(nan, Path::new("/p/n.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3 column 12: '.nan' is not a finite number"),
            "{e}"
        );
        assert!(
            !e.contains("configured policy") && !e.contains("non-finite float"),
            "{e}"
        );
    }
}
