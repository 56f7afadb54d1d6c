//! The schema: the table every valid scenario serialises to, every key present with a value of
//! its type. It says what a key expects ("a number", "an array of 3 numbers") and finds a key
//! that the user put in the wrong table. Under `services`, the entry `*` stands for any
//! service's name.

use std::collections::BTreeMap;

use toml::{Table, Value};
use trifocal_geometry::camera::Calibration;

use super::{Faults, Images, Scenario, ServiceSpec, Services, defaults};

/// The name that stands for any service in the schema's `services` table.
const ANY_SERVICE: &str = "*";

/// The schema table (a unified camera, so that `camera.zeta` is present; one-element lists
/// stand for lists of any length).
pub(super) fn schema() -> Table {
    let any_service = ServiceSpec {
        command: None, // a string or a list: serde's own description says it better
        args: vec![String::new()],
        env: BTreeMap::new(),
        cpu: Some(0),
        publishes: Some(vec![String::new()]),
        subscribes: Some(vec![String::new()]),
        restart: Some(super::RestartPolicy::OnFailure),
        max_restarts: Some(1),
        restart_backoff_s: Some(0.0),
    };
    let reference = Scenario {
        description: String::new(),
        start: [0.0, -1.0, 0.0],
        seed: defaults::seed(),
        noise_px: defaults::noise_px(),
        t_end_s: defaults::t_end_s(),
        camera: Calibration::paper_hypercatadioptric().into(),
        points: Default::default(),
        tracking: Default::default(),
        initial_move: Default::default(),
        references: Default::default(),
        odometry: Default::default(),
        estimator: Default::default(),
        virtual_target: Default::default(),
        control: Default::default(),
        approach: Default::default(),
        limits: Default::default(),
        timing: Default::default(),
        tolerance: Default::default(),
        services: Services(BTreeMap::from([(ANY_SERVICE.to_owned(), any_service)])),
        faults: Faults {
            nan_frames: vec![0],
            empty_frames: vec![0],
            nan_commands: vec![0],
        },
        world: Default::default(),
        render: Default::default(),
        images: Images {
            teach: Some("teach".into()),
            replay: Some("recording".into()),
            record: Some("recording".into()),
        },
    };
    Table::try_from(&reference).expect("the reference scenario serialises to a table")
}

pub(super) fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

/// The value at a dotted `key` of `table`; in the schema, a missing table entry is looked up
/// as [`ANY_SERVICE`] (any name of `services.<name>`).
pub(super) fn lookup<'a>(table: &'a Table, key: &str) -> Option<&'a Value> {
    let mut segments = key.split('.');
    let first = segments.next()?;
    let entry = |t: &'a Table, seg: &str| t.get(seg).or_else(|| t.get(ANY_SERVICE));
    let mut value = entry(table, first)?;
    for seg in segments {
        value = entry(value.as_table()?, seg)?;
    }
    Some(value)
}

/// What the key whose reference value in the schema is `reference` asks for: `a number`,
/// `an array of 3 numbers`, ... (a service's entry also takes its command as a string).
pub(super) fn expected(key: &str, reference: &Value) -> String {
    if key
        .strip_prefix("services.")
        .is_some_and(|name| !name.contains('.'))
    {
        return "a service table, or its command as a string".to_owned();
    }
    match reference {
        Value::Float(_) => "a number".to_owned(),
        Value::Integer(_) => "an integer".to_owned(),
        Value::String(_) => "a string".to_owned(),
        Value::Boolean(_) => "a boolean".to_owned(),
        Value::Datetime(_) => "a datetime".to_owned(),
        Value::Table(_) => "a table".to_owned(),
        Value::Array(a) => {
            let what = match a.first() {
                Some(Value::Float(_)) => "numbers",
                Some(Value::Integer(_)) => "integers",
                Some(Value::String(_)) => "strings",
                _ => "values",
            };
            if a.len() == 1 {
                format!("a list of {what}")
            } else {
                format!("an array of {} {what}", a.len())
            }
        }
    }
}

/// A user's value, as an error message shows it: `a string ("abc")`.
pub(super) fn describe(value: &Value) -> String {
    match value {
        Value::String(s) => format!("a string ({s:?})"),
        Value::Integer(i) => format!("an integer ({i})"),
        Value::Float(f) => format!("a float ({f})"),
        Value::Boolean(b) => format!("a boolean ({b})"),
        Value::Datetime(d) => format!("a datetime ({d})"),
        Value::Array(a) => {
            let n = a.len();
            let s = if n == 1 { "" } else { "s" };
            format!("an array of {n} value{s} ({value})")
        }
        Value::Table(_) => "a table".to_owned(),
    }
}

/// The closest of `names` to `name`, if it is close enough to be a typo (for "did you mean").
pub fn closest<'a>(name: &str, names: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = 2.max(name.chars().count() / 4);
    names
        .into_iter()
        .map(|n| (strsim::levenshtein(n, name), n))
        .filter(|(d, _)| *d <= limit)
        .min()
        .map(|(_, n)| n)
}

/// `; did you mean "..."?` for an unknown `key` whose table has the keys `siblings`: a close
/// sibling, else the same name in another table, else the list of the table's keys.
pub(super) fn unknown_key_hint(key: &str, siblings: &[&str], schema: &Table) -> String {
    let (parent, leaf) = key.rsplit_once('.').unwrap_or(("", key));
    if parent == "services.affinity" {
        // Before the process graph, CPUs were listed per service under [services.affinity].
        return format!(
            "; a service's CPU is now its own key: did you mean \"services.{leaf}.cpu\"?"
        );
    }
    if let Some(close) = closest(leaf, siblings.iter().copied()) {
        return format!("; did you mean \"{}\"?", join_key(parent, close));
    }
    let mut elsewhere = None;
    collect_paths(schema, "", &mut |path| {
        if elsewhere.is_none() && path.rsplit('.').next() == Some(leaf) && path != key {
            // The schema's stand-in for any service's name, as the user would write it.
            elsewhere = Some(path.replace(&format!(".{ANY_SERVICE}."), ".<name>."));
        }
    });
    if let Some(path) = elsewhere {
        return format!("; did you mean \"{path}\"?");
    }
    let table = if parent.is_empty() {
        "top-level keys".to_owned()
    } else {
        format!("keys in [{parent}]")
    };
    format!("; valid {table}: {}", siblings.join(", "))
}

fn collect_paths(table: &Table, prefix: &str, f: &mut impl FnMut(&str)) {
    for (name, value) in table {
        let path = join_key(prefix, name);
        f(&path);
        if let Value::Table(t) = value {
            collect_paths(t, &path, f);
        }
    }
}

/// What to add for a missing required key.
pub(super) fn missing_key_hint(key: &str) -> String {
    match key {
        "start" => "; add start = [x_m, y_m, phi_deg], the robot's start pose".to_owned(),
        "camera" => "; add a [camera] table (model, f_px, cx, cy, width, height; zeta for \
                     model = \"unified\")"
            .to_owned(),
        k if k.starts_with("camera.") => "; [camera] needs model, f_px, cx, cy, width and \
                                          height (and zeta for model = \"unified\")"
            .to_owned(),
        _ => String::new(),
    }
}
