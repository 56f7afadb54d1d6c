//! Fuzz tests of the calibration file loaders (OpenCV FileStorage YAML / JSON, Kalibr): any
//! text, and real calibration files mutated (bytes changed, lines dropped or cut, numbers
//! replaced by NaN, infinities and huge values), is either a valid calibration or an error that
//! says what is wrong. Never a panic.
//!
//! In CI at a small case count; longer: `PROPTEST_CASES=10000 cargo test --release -p
//! trifocal-geometry --test fuzz_calibration` (tests/README.md).

use proptest::prelude::*;
use trifocal_geometry::calibration_file::import_str;

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(128);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

const FILES: [&str; 8] = [
    include_str!("data/calibrations/kalibr-camchain.yaml"),
    include_str!("data/calibrations/omnidir-hyper.yaml"),
    include_str!("data/calibrations/omnidir-para.json"),
    include_str!("data/calibrations/omnidir-wide.yaml"),
    include_str!("data/calibrations/pinhole-equidistant.yaml"),
    include_str!("data/calibrations/pinhole-radtan-k3.json"),
    include_str!("data/calibrations/pinhole-radtan.yaml"),
    include_str!("data/calibrations/pinhole-equidistant.json"),
];

/// Replacements for a number in a file.
const NASTY: [&str; 10] = [
    ".nan", "NaN", "nan", ".inf", "-.inf", "1e308", "-1e308", "1e400", "0", "-0.0",
];

/// One edit of a text.
#[derive(Clone, Debug)]
enum Edit {
    /// Byte `at` (modulo the length) replaced by `with`.
    Byte { at: usize, with: u8 },
    /// The text cut at `at`.
    Cut { at: usize },
    /// Line `at` removed.
    DropLine { at: usize },
    /// The `at`-th number replaced by `NASTY[with]`.
    Number { at: usize, with: usize },
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    proptest::collection::vec(
        prop_oneof![
            (any::<usize>(), any::<u8>()).prop_map(|(at, with)| Edit::Byte { at, with }),
            any::<usize>().prop_map(|at| Edit::Cut { at }),
            any::<usize>().prop_map(|at| Edit::DropLine { at }),
            (any::<usize>(), 0..NASTY.len()).prop_map(|(at, with)| Edit::Number { at, with }),
        ],
        1..6,
    )
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    for e in edits {
        if bytes.is_empty() {
            break;
        }
        match *e {
            Edit::Byte { at, with } => {
                let n = bytes.len();
                bytes[at % n] = with;
            }
            Edit::Cut { at } => bytes.truncate(at % bytes.len()),
            Edit::DropLine { at } => {
                let s = String::from_utf8_lossy(&bytes).into_owned();
                let lines: Vec<&str> = s.lines().collect();
                let i = at % lines.len().max(1);
                let kept: Vec<&str> = lines
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, l)| *l)
                    .collect();
                bytes = kept.join("\n").into_bytes();
            }
            Edit::Number { at, with } => {
                let s = String::from_utf8_lossy(&bytes).into_owned();
                let numbers: Vec<(usize, usize)> = number_spans(&s);
                if let Some(&(a, b)) = numbers.get(at % numbers.len().max(1)) {
                    bytes = format!("{}{}{}", &s[..a], NASTY[with], &s[b..]).into_bytes();
                }
            }
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Where the numbers of a text are (runs of digits, `.`, `e`, `-`, `+` starting with a digit).
fn number_spans(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let start = i;
            while i < b.len() && (b[i].is_ascii_digit() || b".eE-+".contains(&b[i])) {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

fn check(text: &str, camera: Option<&str>) -> Result<(), TestCaseError> {
    match import_str(text, camera) {
        Ok(calibration) => {
            // What is accepted is a usable camera.
            prop_assert!(calibration.validate().is_ok(), "{calibration:?}");
        }
        Err(e) => {
            let message = e.to_string();
            prop_assert!(
                message.trim().len() >= 8,
                "unclear error {message:?} for:\n{text}"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn any_text_is_a_calibration_or_a_clear_error(text in "\\PC{0,400}") {
        check(&text, None)?;
    }

    #[test]
    fn yaml_like_text_is_a_calibration_or_a_clear_error(
        lines in proptest::collection::vec(
            ("[a-zA-Z_]{1,12}", prop_oneof![
                Just("".to_owned()),
                "-?[0-9]{1,4}(\\.[0-9]{0,6})?(e-?[0-9]{1,3})?",
                Just("[1, 2, 3]".to_owned()),
                Just("!!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 0, 0]".to_owned()),
                "\\PC{0,20}",
            ]),
            0..12,
        ),
        header in any::<bool>(),
    ) {
        let mut text = if header { "%YAML:1.0\n---\n".to_owned() } else { String::new() };
        for (k, v) in &lines {
            text.push_str(&format!("{k}: {v}\n"));
        }
        check(&text, None)?;
    }

    #[test]
    fn mutated_calibration_files_are_calibrations_or_clear_errors(
        file in 0..FILES.len(),
        edits in edits(),
        camera in prop_oneof![Just(None), Just(Some("cam0")), Just(Some("cam7")), Just(Some(""))],
    ) {
        let text = apply(FILES[file], &edits);
        check(&text, camera)?;
    }
}

/// The unmutated files load (so the mutations start from something valid).
#[test]
fn the_seed_files_load() {
    for (i, text) in FILES.iter().enumerate() {
        import_str(text, None).unwrap_or_else(|e| panic!("file {i}: {e}"));
    }
}
