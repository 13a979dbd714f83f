//! Broken copies of `hand-specs/shadow_right.toml`: every `SpecError` names the
//! file, the line and the field of the mistake.

use std::path::PathBuf;

use teleopd_hand_spec::{HandSpec, SpecError};
use teleopd_tests::spec_path;

struct Broken {
    _dir: tempfile::TempDir,
    path: PathBuf,
    text: String,
}

/// Copy shadow_right.toml to a temp dir with `old` (which must occur exactly once) replaced.
fn broken(old: &str, new: &str) -> Broken {
    let original = std::fs::read_to_string(spec_path("shadow_right")).expect("spec");
    assert_eq!(
        original.matches(old).count(),
        1,
        "pattern must be unique: {old:?}"
    );
    let text = original.replacen(old, new, 1);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("shadow_right.toml");
    std::fs::write(&path, &text).expect("write");
    Broken {
        _dir: dir,
        path,
        text,
    }
}

impl Broken {
    /// 1-based line of the (unique) line equal to `line` after trimming.
    fn line_of(&self, line: &str) -> usize {
        let hits: Vec<usize> = self
            .text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.trim() == line)
            .map(|(i, _)| i + 1)
            .collect();
        assert_eq!(
            hits.len(),
            1,
            "{line:?} must be a unique line, found at {hits:?}"
        );
        hits[0]
    }

    /// 1-based line of the `n`th (0-based) line equal to `line`.
    fn nth_line_of(&self, line: &str, n: usize) -> usize {
        self.text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.trim() == line)
            .map(|(i, _)| i + 1)
            .nth(n)
            .unwrap_or_else(|| panic!("no {n}th {line:?}"))
    }

    fn error(&self) -> SpecError {
        let e = HandSpec::load(&self.path).expect_err("broken spec must not load");
        assert_eq!(e.file, self.path, "{e}");
        // The Display form leads with file:line.
        if let Some(line) = e.line {
            let shown = e.to_string();
            let prefix = format!("{}:{line}: ", self.path.display());
            assert!(shown.starts_with(&prefix), "{shown}");
        }
        e
    }
}

fn expect(e: &SpecError, line: usize, field: &str, message_has: &str) {
    assert_eq!(e.line, Some(line), "{e}");
    assert_eq!(e.field, field, "{e}");
    assert!(
        e.message.contains(message_has),
        "message {:?} lacks {message_has:?}",
        e.message
    );
}

#[test]
fn the_unbroken_copy_loads() {
    let b = broken("[hand]\n", "[hand]\n");
    let spec = HandSpec::load(&b.path).expect("pristine copy loads");
    assert_eq!(spec.dofs.len(), 24);
}

#[test]
fn unknown_parent_link() {
    let b = broken(
        "parent = \"ffknuckle\"\nchild = \"ffproximal\"",
        "parent = \"ffknuckel\"\nchild = \"ffproximal\"",
    );
    let e = b.error();
    expect(
        &e,
        b.line_of("parent = \"ffknuckel\""),
        "joint[FFJ3].parent",
        "ffknuckel",
    );
}

#[test]
fn misspelt_key_in_defaults() {
    let b = broken("max_velocity = 3.0\n", "max_velocty = 3.0\n");
    let e = b.error();
    assert_eq!(e.line, Some(b.line_of("max_velocty = 3.0")), "{e}");
    assert!(e.message.contains("max_velocty"), "{e}");
}

#[test]
fn misspelt_key_in_a_joint() {
    let b = broken(
        "name = \"MFJ3\"\nparent = \"mfknuckle\"\nchild = \"mfproximal\"\nxyz = [0.0, 0.0, 0.0]\naxis",
        "name = \"MFJ3\"\nparent = \"mfknuckle\"\nchild = \"mfproximal\"\nxyz = [0.0, 0.0, 0.0]\naxsi",
    );
    let e = b.error();
    assert_eq!(e.line, Some(b.line_of("axsi = [1.0, 0.0, 0.0]")), "{e}");
    assert!(e.message.contains("axsi"), "{e}");
}

#[test]
fn lower_above_upper() {
    let b = broken(
        "name = \"FFJ3\"\nparent = \"ffknuckle\"\nchild = \"ffproximal\"\nxyz = [0.0, 0.0, 0.0]\naxis = [1.0, 0.0, 0.0]\nlower = -0.261799",
        "name = \"FFJ3\"\nparent = \"ffknuckle\"\nchild = \"ffproximal\"\nxyz = [0.0, 0.0, 0.0]\naxis = [1.0, 0.0, 0.0]\nlower = 2.0",
    );
    let e = b.error();
    expect(
        &e,
        b.line_of("lower = 2.0"),
        "joint[FFJ3].lower",
        "lower < upper",
    );
}

#[test]
fn missing_max_velocity() {
    // Without the [defaults] value the first joint that relied on it is reported.
    let b = broken("max_velocity = 3.0\n", "");
    let e = b.error();
    expect(
        &e,
        b.line_of("name = \"FFJ4\""),
        "joint[FFJ4].max_velocity",
        "max_velocity",
    );
}

#[test]
fn unknown_link_in_first_vector_pair() {
    let b = broken(
        "{ origin = \"palm\", task = \"thtip\", human = [0, 4] },",
        "{ origin = \"palm\", task = \"thtipp\", human = [0, 4] },",
    );
    let e = b.error();
    expect(
        &e,
        b.line_of("{ origin = \"palm\", task = \"thtipp\", human = [0, 4] },"),
        "retarget.vector.pairs[0].task",
        "thtipp",
    );
}

#[test]
fn unknown_link_in_third_vector_pair() {
    let b = broken(
        "{ origin = \"palm\", task = \"mftip\", human = [0, 12] },",
        "{ origin = \"palm\", task = \"mftipp\", human = [0, 12] },",
    );
    let e = b.error();
    expect(
        &e,
        b.line_of("{ origin = \"palm\", task = \"mftipp\", human = [0, 12] },"),
        "retarget.vector.pairs[2].task",
        "mftipp",
    );
}

#[test]
fn duplicate_joint_name() {
    let b = broken("name = \"MFJ4\"", "name = \"FFJ4\"");
    let e = b.error();
    expect(
        &e,
        b.nth_line_of("name = \"FFJ4\"", 1),
        "joint[FFJ4].name",
        "duplicate",
    );
}
