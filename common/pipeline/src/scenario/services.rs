//! `[services.<name>]`: the processes of a multi-process run, as data. The built-in services
//! (camera, tensor, control, plant) run unless changed: a table of the same name changes one
//! (another command, arguments, environment, a CPU, other topics), a table of another name adds
//! a process. Which topics each built-in service uses is part of the message contract; the
//! launcher merges that table with these declarations into the run's process graph and checks
//! it (`trifocal_runtime::graph`). Nothing here knows about IPC.
//!
//! `services.camera = "my-camera"` is short for `[services.camera] command = "my-camera"`.

use std::collections::BTreeMap;
use std::fmt;

use serde::de::value::MapAccessDeserializer;
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

use super::InvalidValue;

/// The declared processes, by name.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Services(pub BTreeMap<String, ServiceSpec>);

/// One process of the run, as declared. Every field is optional: what is absent is the
/// built-in service's (for a built-in name) or nothing.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceSpec {
    /// The program with its first arguments: a binary name (found next to the launcher, then
    /// on `PATH`), a path, or an argv list such as `["python3", "my_camera.py"]`. Absent: the
    /// built-in binary `trifocal-<name>`.
    #[serde(
        default,
        deserialize_with = "command_line",
        skip_serializing_if = "Option::is_none"
    )]
    pub command: Option<Vec<String>>,
    /// Arguments after the command's; the launcher adds `--domain NAME --scenario FILE
    /// --run-dir DIR` after these.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub args: Vec<String>,
    /// Environment variables set for the process (on top of the launcher's).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub env: BTreeMap<String, String>,
    /// The CPU (0-based) the process is pinned to; absent: the scheduler decides.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    /// Topics it publishes (short names: `feature_frame`, ...). Absent: the built-in
    /// service's, or none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub publishes: Option<Vec<String>>,
    /// Topics it subscribes to. Absent: the built-in service's, or none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subscribes: Option<Vec<String>>,
    /// What the launcher does when the process dies during the run. Absent: `never`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart: Option<RestartPolicy>,
    /// With `restart = "on-failure"`: restarts allowed in one run (the next death ends it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_restarts: Option<u32>,
    /// With `restart = "on-failure"`: how long the launcher waits before starting the process
    /// again, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_backoff_s: Option<f64>,
}

/// `[services.<name>] restart`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A dead process ends the run.
    #[default]
    Never,
    /// A process that dies is started again, up to `max_restarts` times.
    OnFailure,
}

/// The services whose state survives a restart: the tensor service gets the reference views
/// again, control its checkpoint (docs/CONTRACT.md, "Restarts").
pub const RESTARTABLE: [&str; 2] = ["tensor", "control"];

/// Default of `max_restarts`.
pub const DEFAULT_MAX_RESTARTS: u32 = 3;
/// Largest `max_restarts`.
pub const MAX_RESTARTS: u32 = 100;
/// Default of `restart_backoff_s`, s.
pub const DEFAULT_RESTART_BACKOFF_S: f64 = 0.5;
/// Largest `restart_backoff_s`, s: beyond it the plant's and the launcher's watchdogs would
/// end a lockstep run first.
pub const MAX_RESTART_BACKOFF_S: f64 = 10.0;

/// A service's restart policy once resolved: restarts allowed, and the wait before each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Restart {
    pub max_restarts: u32,
    pub backoff_s: f64,
}

impl ServiceSpec {
    /// `Some` when the process is restarted on failure ([`RestartPolicy::OnFailure`]).
    pub fn restart(&self) -> Option<Restart> {
        (self.restart == Some(RestartPolicy::OnFailure)).then(|| Restart {
            max_restarts: self.max_restarts.unwrap_or(DEFAULT_MAX_RESTARTS),
            backoff_s: self.restart_backoff_s.unwrap_or(DEFAULT_RESTART_BACKOFF_S),
        })
    }
}

/// A command given as one string (the program) or as a list (the program and its arguments).
fn command_line<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<String>>, D::Error> {
    struct Argv;
    impl<'de> Visitor<'de> for Argv {
        type Value = Vec<String>;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a program (a string) or a program and its arguments (a list of strings)")
        }
        fn visit_str<E: de::Error>(self, program: &str) -> Result<Vec<String>, E> {
            Ok(vec![program.to_owned()])
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<String>, A::Error> {
            let mut argv = Vec::new();
            while let Some(arg) = seq.next_element::<String>()? {
                argv.push(arg);
            }
            Ok(argv)
        }
    }
    d.deserialize_any(Argv).map(Some)
}

/// A service entry: its table, or (the short form) its command as a string.
struct Entry(ServiceSpec);

impl<'de> Deserialize<'de> for Entry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct TableOrCommand;
        impl<'de> Visitor<'de> for TableOrCommand {
            type Value = ServiceSpec;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a service table, or its command as a string")
            }
            fn visit_str<E: de::Error>(self, program: &str) -> Result<ServiceSpec, E> {
                Ok(ServiceSpec {
                    command: Some(vec![program.to_owned()]),
                    ..ServiceSpec::default()
                })
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<ServiceSpec, A::Error> {
                ServiceSpec::deserialize(MapAccessDeserializer::new(map))
            }
        }
        d.deserialize_any(TableOrCommand).map(Entry)
    }
}

impl<'de> Deserialize<'de> for Services {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let entries = BTreeMap::<String, Entry>::deserialize(d)?;
        Ok(Services(
            entries.into_iter().map(|(k, v)| (k, v.0)).collect(),
        ))
    }
}

/// Rewrites every `services.<name> = "command"` of a parsed table as its table,
/// `{ command = "command" }`, so that an override can set a key inside it.
pub(super) fn expand_short_forms(table: &mut toml::Table) {
    let Some(toml::Value::Table(services)) = table.get_mut("services") else {
        return;
    };
    for (_, entry) in services.iter_mut() {
        if let toml::Value::String(program) = entry {
            let mut table = toml::Table::new();
            table.insert("command".to_owned(), toml::Value::String(program.clone()));
            *entry = toml::Value::Table(table);
        }
    }
}

/// Longest service name.
const MAX_NAME: usize = 40;

impl Services {
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The declaration of `name`, if any.
    pub fn get(&self, name: &str) -> Option<&ServiceSpec> {
        self.0.get(name)
    }

    /// The declaration of `name`, created empty (all built-in defaults) if absent.
    pub fn spec_mut(&mut self, name: &str) -> &mut ServiceSpec {
        self.0.entry(name.to_owned()).or_default()
    }

    /// The declarations, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &ServiceSpec)> {
        self.0.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// What can be checked without the message contract: names, commands, environment, CPUs.
    /// The topics are checked by the launcher against the contract.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        for (name, spec) in self.iter() {
            let table = format!("services.{name}");
            let valid_name = (1..=MAX_NAME).contains(&name.len())
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !valid_name {
                return Err(InvalidValue::new(
                    &table,
                    format!(
                        "{table}: a service's name is 1 to {MAX_NAME} letters, digits, '_' or \
                         '-' (it names its log file, logs/<name>.jsonl)"
                    ),
                ));
            }
            let key = |field: &str| format!("{table}.{field}");
            if let Some(argv) = &spec.command
                && argv.first().is_none_or(|p| p.trim().is_empty())
            {
                return Err(InvalidValue::new(
                    key("command"),
                    format!("{} must name a program", key("command")),
                ));
            }
            let args = spec.command.iter().flatten().chain(&spec.args);
            if let Some(arg) = args.into_iter().find(|a| a.contains('\0')) {
                return Err(InvalidValue::new(
                    key("args"),
                    format!("{table}: the argument {arg:?} contains a NUL byte"),
                ));
            }
            for (var, value) in &spec.env {
                if var.is_empty() || var.contains(['=', '\0']) || value.contains('\0') {
                    return Err(InvalidValue::new(
                        key("env"),
                        format!(
                            "{}: {var:?} = {value:?} is not an environment variable (a non-empty \
                             name without '=', no NUL byte)",
                            key("env")
                        ),
                    ));
                }
            }
            validate_restart(name, spec)?;
            if let Some(cpu) = spec.cpu.filter(|&c| c >= 1024) {
                return Err(InvalidValue::new(
                    key("cpu"),
                    format!("{} = {cpu} is not a CPU number", key("cpu")),
                ));
            }
        }
        Ok(())
    }
}

/// `restart`, `max_restarts`, `restart_backoff_s` of `[services.<name>]`.
fn validate_restart(name: &str, spec: &ServiceSpec) -> Result<(), InvalidValue> {
    let key = |field: &str| format!("services.{name}.{field}");
    let on = spec.restart == Some(RestartPolicy::OnFailure);
    if on && !RESTARTABLE.contains(&name) {
        return Err(InvalidValue::new(
            key("restart"),
            format!(
                "{} = \"on-failure\": only the {} services recover their state when started \
                 again during a run; a restarted {name} would not go on where it stopped",
                key("restart"),
                RESTARTABLE.join(" and ")
            ),
        ));
    }
    let needs_policy = |field: &str| {
        InvalidValue::new(
            key(field),
            format!(
                "{} is set but {} is not \"on-failure\"",
                key(field),
                key("restart")
            ),
        )
    };
    if let Some(n) = spec.max_restarts {
        if !on {
            return Err(needs_policy("max_restarts"));
        }
        if !(1..=MAX_RESTARTS).contains(&n) {
            return Err(InvalidValue::new(
                key("max_restarts"),
                format!(
                    "{} = {n} is out of range: 1 to {MAX_RESTARTS} restarts per run",
                    key("max_restarts")
                ),
            ));
        }
    }
    if let Some(s) = spec.restart_backoff_s {
        if !on {
            return Err(needs_policy("restart_backoff_s"));
        }
        if !(s.is_finite() && (0.0..=MAX_RESTART_BACKOFF_S).contains(&s)) {
            return Err(InvalidValue::new(
                key("restart_backoff_s"),
                format!(
                    "{} = {s} is out of range: 0 to {MAX_RESTART_BACKOFF_S} s",
                    key("restart_backoff_s")
                ),
            ));
        }
    }
    Ok(())
}
