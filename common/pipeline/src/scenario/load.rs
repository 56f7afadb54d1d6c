//! Loading: TOML text, `--set` overrides, serde through [`ValueDeserializer`], the range checks
//! and the caller's own check, each failure turned into a [`ScenarioError`] that names the file,
//! the key, the `--set` argument that caused it or the line of the file.

use std::path::Path;

use serde_path_to_error::Segment;
use toml::{Table, Value};

use super::de::{DeError, ValueDeserializer, quoted};
use super::overrides::Override;
use super::schema::{
    closest, describe, expected, join_key, lookup, missing_key_hint, schema, unknown_key_hint,
};
use super::services::expand_short_forms;
use super::{InvalidValue, Scenario, ScenarioError, ScenarioErrorKind};

/// A check of the caller's that runs after the range checks (the launcher checks the process
/// graph against the message contract); its error is reported like theirs.
pub type ExtraCheck<'a> = &'a dyn Fn(&Scenario) -> Result<(), InvalidValue>;

impl Scenario {
    /// Reads, parses and validates a scenario file. Errors name the path as given.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Self::load_with_overrides(path, &[])
    }

    /// [`Scenario::load`], with `--set KEY=VALUE` overrides applied, in order, before the
    /// deserialisation and the validation. KEY is a dotted path (`camera.zeta`, `start`,
    /// `points.count`); VALUE is a TOML value (`0.9`, `1`, `[4, -9, 40]`, `"initial-current"`,
    /// `{ count = 80, layout = "band" }`), or a bare word taken as a string
    /// (`virtual_target.source=initial-current`). Integers are accepted for number keys.
    /// Intermediate tables are created as needed; a key outside the schema is an error that
    /// names the `--set` argument.
    pub fn load_with_overrides(
        path: &Path,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        Self::load_checked(path, overrides, &|_| Ok(()))
    }

    /// [`Scenario::load_with_overrides`] with a check of the caller's after the range checks,
    /// whose error names the file, the `--set` argument or the line like theirs.
    pub fn load_checked(
        path: &Path,
        overrides: &[String],
        check: ExtraCheck<'_>,
    ) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioErrorKind::Io {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &origin, path.parent(), overrides, check)
    }

    /// Parses and validates a scenario from TOML text; `origin` (usually the file name) starts
    /// every error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        Self::from_toml_str_with_overrides(text, origin, &[])
    }

    /// [`Scenario::from_toml_str`] with `--set` overrides (see
    /// [`Scenario::load_with_overrides`]).
    pub fn from_toml_str_with_overrides(
        text: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        Self::from_toml_str_checked(text, origin, overrides, &|_| Ok(()))
    }

    /// [`Scenario::from_toml_str_with_overrides`] with a check of the caller's (see
    /// [`Scenario::load_checked`]).
    /// A relative `camera.calibration` file is found from the current directory.
    pub fn from_toml_str_checked(
        text: &str,
        origin: &str,
        overrides: &[String],
        check: ExtraCheck<'_>,
    ) -> Result<Scenario, ScenarioError> {
        Self::parse(text, origin, None, overrides, check)
    }

    /// The text of a scenario in `dir` (where relative file names point).
    fn parse(
        text: &str,
        origin: &str,
        dir: Option<&Path>,
        overrides: &[String],
        check: ExtraCheck<'_>,
    ) -> Result<Scenario, ScenarioError> {
        let mut table: Table =
            text.parse()
                .map_err(|e: toml::de::Error| ScenarioErrorKind::Syntax {
                    origin: origin.to_owned(),
                    message: e.to_string().trim_end().to_owned(),
                })?;
        let mut applied = Vec::with_capacity(overrides.len());
        for arg in overrides {
            let bad = |message: String| ScenarioErrorKind::BadOverride {
                origin: origin.to_owned(),
                arg: arg.clone(),
                message,
            };
            let ov = Override::parse(arg).map_err(bad)?;
            expand_short_forms(&mut table);
            ov.apply(&mut table).map_err(bad)?;
            applied.push(ov);
        }
        let blame = Blame {
            text,
            origin,
            applied: &applied,
        };
        import_calibration(&mut table, dir).map_err(|error| blame.invalid(error))?;
        resolve_image_paths(&mut table, dir);
        let root = Value::Table(table);
        let scenario: Scenario = serde_path_to_error::deserialize(ValueDeserializer(&root))
            .map_err(|e| blame.deserialisation(&root, e))?;
        scenario
            .validate()
            .and_then(|()| check(&scenario))
            .map_err(|error| blame.invalid(error))?;
        Ok(scenario)
    }

    /// The scenario as TOML text, every key explicit (e.g. to record the scenario of a run);
    /// [`Scenario::from_toml_str`] reads it back to an equal scenario. Fails only for values
    /// TOML cannot hold (a `seed` above `i64::MAX`, which no file can give).
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

/// The `[camera]` keys a calibration gives.
const CALIBRATION_KEYS: [&str; 10] = [
    "model",
    "zeta",
    "f_px",
    "fy_px",
    "skew_px",
    "cx",
    "cy",
    "width",
    "height",
    "distortion",
];

/// `[camera] calibration = "FILE"` (and `calibration_camera`, a Kalibr chain's camera): another
/// tool's calibration file ([`trifocal_geometry::calibration_file`]: OpenCV FileStorage, Kalibr)
/// in place of the calibration keys, which must then be absent. `dir` is where a relative name
/// points (the scenario file's directory). The scenario holds the calibration itself from then
/// on: a run records it key by key.
fn import_calibration(table: &mut Table, dir: Option<&Path>) -> Result<(), InvalidValue> {
    let Some(Value::Table(camera)) = table.get_mut("camera") else {
        return Ok(());
    };
    let Some(file) = camera.remove("calibration") else {
        if camera.contains_key("calibration_camera") {
            return Err(InvalidValue::new(
                "camera.calibration_camera",
                "camera.calibration_camera names a camera of a calibration file: set \
                 camera.calibration too",
            ));
        }
        return Ok(());
    };
    let key = "camera.calibration";
    let Value::String(file) = file else {
        return Err(InvalidValue::new(
            key,
            format!("{key} must be a file name (a string), got {file}"),
        ));
    };
    let which = match camera.remove("calibration_camera") {
        None => None,
        Some(Value::String(s)) => Some(s),
        Some(v) => {
            return Err(InvalidValue::new(
                "camera.calibration_camera",
                format!("camera.calibration_camera must be a camera's name (cam0, ...), got {v}"),
            ));
        }
    };
    let given: Vec<String> = CALIBRATION_KEYS
        .iter()
        .filter(|k| camera.contains_key(**k))
        .map(|k| format!("camera.{k}"))
        .collect();
    if !given.is_empty() {
        let mut e = InvalidValue::new(
            key,
            format!(
                "{key} = {file:?} gives the calibration, and so do {}: keep one or the other",
                given.join(", ")
            ),
        );
        e.related = given;
        return Err(e);
    }
    let path = dir.map_or_else(|| Path::new(&file).to_path_buf(), |d| d.join(&file));
    let calibration = trifocal_geometry::calibration_file::import(&path, which.as_deref())
        .map_err(|e| InvalidValue::new(key, format!("{key}: {e}")))?;
    let Ok(Value::Table(fields)) = Value::try_from(&calibration) else {
        return Err(InvalidValue::new(
            key,
            format!("{key}: {} holds values TOML cannot hold", path.display()),
        ));
    };
    camera.extend(fields);
    Ok(())
}

/// `[images]` paths relative to the scenario file's folder, as `camera.calibration`: the
/// resolved scenario (what the services read from the run directory) holds them whole. A
/// scenario given as text (no folder) keeps its names, relative to the current directory.
fn resolve_image_paths(table: &mut Table, dir: Option<&Path>) {
    let (Some(dir), Some(Value::Table(images))) = (dir, table.get_mut("images")) else {
        return;
    };
    for key in ["teach", "replay", "record"] {
        if let Some(Value::String(p)) = images.get_mut(key)
            && Path::new(p.as_str()).is_relative()
        {
            // Absolute, not only joined: the services read the resolved scenario from the run
            // directory, where a relative name would point elsewhere.
            let joined = dir.join(p.as_str());
            let whole = std::path::absolute(&joined).unwrap_or(joined);
            *p = whole.to_string_lossy().into_owned();
        }
    }
}

/// Where a problem came from: the last override that touched one of its keys, else the file
/// (with the line of the first of the keys that the file has).
struct Blame<'a> {
    text: &'a str,
    origin: &'a str,
    applied: &'a [Override],
}

impl Blame<'_> {
    fn source(&self, keys: &[&str]) -> (Option<String>, Option<usize>) {
        let set = self
            .applied
            .iter()
            .rev()
            .find(|ov| keys.iter().any(|k| ov.touches(k)))
            .map(|ov| ov.arg.clone());
        let line = match set {
            Some(_) => None,
            None => keys.iter().find_map(|k| key_line(self.text, k)),
        };
        (set, line)
    }

    /// A failed range check, or the caller's.
    fn invalid(&self, error: InvalidValue) -> ScenarioError {
        let mut keys = vec![error.key.as_str()];
        keys.extend(error.related.iter().map(String::as_str));
        let (set, line) = self.source(&keys);
        ScenarioErrorKind::Invalid {
            origin: self.origin.to_owned(),
            error,
            line,
            set,
        }
        .into()
    }

    /// What serde refused, at the dotted key it was at.
    fn deserialisation(
        &self,
        user: &Value,
        e: serde_path_to_error::Error<DeError>,
    ) -> ScenarioError {
        // Map keys make the dotted key; an array element's error is its array's.
        let path = e
            .path()
            .iter()
            .filter_map(|s| match s {
                Segment::Map { key } => Some(key.as_str()),
                _ => None,
            })
            .collect::<Vec<_>>()
            .join(".");
        let origin = self.origin.to_owned();
        let user_value = user.as_table().and_then(|t| lookup_user(t, &path));
        let schema = schema();
        let reference = lookup(&schema, &path);
        let wrong_type = |fallback: String| {
            let (set, line) = self.source(&[&path]);
            ScenarioErrorKind::WrongType {
                origin: origin.clone(),
                key: path.clone(),
                expected: match (reference, user_value) {
                    (Some(Value::Integer(_)), Some(Value::Integer(_))) => {
                        "a non-negative integer".to_owned()
                    }
                    (Some(r), _) => expected(&path, r),
                    // Not in the schema (an environment variable's value): serde's words.
                    (None, _) => fallback,
                },
                found: user_value.map_or_else(|| "nothing".to_owned(), describe),
                line,
                set,
            }
        };
        let bad_value = |message: String| {
            let (set, line) = self.source(&[&path]);
            ScenarioErrorKind::BadValue {
                origin: origin.clone(),
                key: path.clone(),
                message,
                line,
                set,
            }
        };
        match e.into_inner() {
            DeError::Missing(field) => {
                let key = join_key(&path, field);
                let (set, _) = self.source(&[&key]);
                ScenarioErrorKind::MissingKey {
                    origin,
                    hint: missing_key_hint(&key),
                    key,
                    set,
                }
            }
            DeError::Unknown { field, expected } => {
                // The path names the unknown key itself.
                let key = if path.rsplit('.').next() == Some(field.as_str()) {
                    path.clone()
                } else {
                    join_key(&path, &field)
                };
                let (set, line) = self.source(&[&key]);
                ScenarioErrorKind::UnknownKey {
                    origin,
                    hint: unknown_key_hint(&key, expected, &schema),
                    key,
                    line,
                    set,
                }
            }
            DeError::Type { expected } => wrong_type(expected),
            // A negative integer for an unsigned key is a type error; a too large one is not.
            DeError::Value { expected, .. }
                if matches!(user_value, Some(Value::Integer(i)) if *i < 0) =>
            {
                wrong_type(expected)
            }
            DeError::Value { found, .. } => bad_value(format!("{found} is out of range")),
            DeError::Variant { variant, expected } => {
                let hint = closest(&variant, expected.iter().copied())
                    .map(|v| format!("; did you mean \"{v}\"?"))
                    .unwrap_or_default();
                bad_value(format!(
                    "\"{variant}\" is not one of {}{hint}",
                    quoted(expected)
                ))
            }
            DeError::Custom(message) => bad_value(message),
        }
        .into()
    }
}

/// The user's value at a dotted key.
fn lookup_user<'a>(table: &'a Table, key: &str) -> Option<&'a Value> {
    let mut segments = key.split('.');
    let mut value = table.get(segments.next()?)?;
    for seg in segments {
        value = value.as_table()?.get(seg)?;
    }
    Some(value)
}

/// 1-based line of a dotted key in the TOML text, if the text has it (toml's spans).
fn key_line(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let segments: Vec<&str> = key.split('.').collect();
    for (i, seg) in segments.iter().enumerate() {
        let (k, v) = table.get_key_value(*seg)?;
        if i + 1 == segments.len() {
            let offset = k.span().start.min(text.len());
            return Some(text[..offset].matches('\n').count() + 1);
        }
        table = v.get_ref().as_table()?;
    }
    None
}
