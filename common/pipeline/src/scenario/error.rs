//! Why a scenario was rejected: [`ScenarioError`] (the file, the key, the `--set` argument and
//! the line) and [`InvalidValue`], what a range check reports.

/// A value that fails a range check of [`Scenario::validate`](super::Scenario::validate). The message starts with the
/// dotted key, e.g. `camera.zeta = 1.5 is outside [0, 1]`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct InvalidValue {
    /// The dotted key at fault, e.g. `camera.zeta`.
    pub key: String,
    /// Other keys the check involves (`points.r_max_m` for `points.r_min_m < points.r_max_m`).
    pub related: Vec<String>,
    /// The full message, starting with the key.
    pub message: String,
}

impl InvalidValue {
    /// A failed check of `key`; `message` starts with the key.
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            related: Vec::new(),
            message: message.into(),
        }
    }

    /// Another key the check involves: an override of it is blamed too.
    pub fn with_related(mut self, key: impl Into<String>) -> Self {
        self.related.push(key.into());
        self
    }
}

/// Why a scenario was rejected. Every message starts with the file (the `origin`), names the
/// dotted key at fault, says when the problem came from a `--set KEY=VALUE` override, and gives
/// the line of the key in the file when it is known.
///
/// A pointer-sized wrapper around [`ScenarioErrorKind`] (which has the details), so that
/// `Result<_, ScenarioError>` and the error enums that wrap it stay small.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(transparent)]
pub struct ScenarioError(Box<ScenarioErrorKind>);

impl ScenarioError {
    /// What went wrong, in detail.
    pub fn kind(&self) -> &ScenarioErrorKind {
        &self.0
    }

    /// The file (or origin) the error is about.
    pub fn origin(&self) -> &str {
        self.0.origin()
    }

    /// The dotted key at fault, when the error is about one key.
    pub fn key(&self) -> Option<&str> {
        self.0.key()
    }

    /// The `--set KEY=VALUE` argument the error came from, if any.
    pub fn set_arg(&self) -> Option<&str> {
        self.0.set_arg()
    }
}

impl From<ScenarioErrorKind> for ScenarioError {
    fn from(kind: ScenarioErrorKind) -> Self {
        Self(Box::new(kind))
    }
}

/// The kinds of [`ScenarioError`]; the `Display` of each is the full message.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScenarioErrorKind {
    /// The file could not be read.
    #[error("cannot read {origin}: {message}")]
    Io {
        /// The file.
        origin: String,
        /// The operating system's message.
        message: String,
    },
    /// The text is not TOML (toml's message: line, column and a snippet).
    #[error("{origin}: invalid TOML: {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// toml's message.
        message: String,
    },
    /// A `--set` argument is malformed (no `=`, empty key or value, unparsable value, or a path
    /// through a value that is not a table).
    #[error("{origin}: --set {arg}: {message}")]
    BadOverride {
        /// The file the override applies to.
        origin: String,
        /// The argument as given.
        arg: String,
        /// What is wrong with it.
        message: String,
    },
    /// A key that is not part of the schema (a typo, or a key in the wrong table).
    #[error("{origin}: {}unknown key \"{key}\"{}{hint}", set_prefix(.set), line_suffix(.line))]
    UnknownKey {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// Line of the key in the file (1-based), when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that introduced it, if any.
        set: Option<String>,
        /// A suggestion (`; did you mean ...`) or the list of valid keys; may be empty.
        hint: String,
    },
    /// A required key (`start`, `camera`, or one of the camera's) is absent.
    #[error("{origin}: {}missing key \"{key}\"{hint}", set_prefix(.set))]
    MissingKey {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// The `--set` argument that replaced the enclosing table, if any.
        set: Option<String>,
        /// What to add; may be empty.
        hint: String,
    },
    /// A value of the wrong TOML type (a string for a number, an array of the wrong length...).
    #[error(
        "{origin}: {}{key}: expected {expected}, found {found}{}",
        set_prefix(.set),
        line_suffix(.line)
    )]
    WrongType {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// What the schema wants, e.g. `a number`.
        expected: String,
        /// What was given, e.g. `a string ("abc")`.
        found: String,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set it, if any.
        set: Option<String>,
    },
    /// A value of the right type that serde rejects (an unknown enum variant, an integer too
    /// large for its field); the message is serde's.
    #[error("{origin}: {}{}{message}{}", set_prefix(.set), key_prefix(.key), line_suffix(.line))]
    BadValue {
        /// The file.
        origin: String,
        /// Dotted key (empty if serde did not say).
        key: String,
        /// serde's message.
        message: String,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set it, if any.
        set: Option<String>,
    },
    /// A value outside its range ([`Scenario::validate`](super::Scenario::validate)).
    #[error("{origin}: {}{error}{}", set_prefix(.set), line_suffix(.line))]
    Invalid {
        /// The file.
        origin: String,
        /// The failed check.
        error: InvalidValue,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set the key, if any.
        set: Option<String>,
    },
}

fn set_prefix(set: &Option<String>) -> String {
    set.as_ref()
        .map(|arg| format!("--set {arg}: "))
        .unwrap_or_default()
}

fn line_suffix(line: &Option<usize>) -> String {
    line.map(|l| format!(" (line {l})")).unwrap_or_default()
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("{key}: ")
    }
}

impl ScenarioErrorKind {
    /// The file (or origin) the error is about.
    pub fn origin(&self) -> &str {
        match self {
            Self::Io { origin, .. }
            | Self::Syntax { origin, .. }
            | Self::BadOverride { origin, .. }
            | Self::UnknownKey { origin, .. }
            | Self::MissingKey { origin, .. }
            | Self::WrongType { origin, .. }
            | Self::BadValue { origin, .. }
            | Self::Invalid { origin, .. } => origin,
        }
    }

    /// The dotted key at fault, when the error is about one key.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Io { .. } | Self::Syntax { .. } => None,
            Self::BadOverride { arg, .. } => arg
                .split_once('=')
                .map(|(k, _)| k.trim())
                .filter(|k| !k.is_empty()),
            Self::UnknownKey { key, .. }
            | Self::MissingKey { key, .. }
            | Self::WrongType { key, .. } => Some(key),
            Self::BadValue { key, .. } => (!key.is_empty()).then_some(key.as_str()),
            Self::Invalid { error, .. } => Some(&error.key),
        }
    }

    /// The `--set KEY=VALUE` argument the error came from, if any.
    pub fn set_arg(&self) -> Option<&str> {
        match self {
            Self::BadOverride { arg, .. } => Some(arg),
            Self::UnknownKey { set, .. }
            | Self::MissingKey { set, .. }
            | Self::WrongType { set, .. }
            | Self::BadValue { set, .. }
            | Self::Invalid { set, .. } => set.as_deref(),
            Self::Io { .. } | Self::Syntax { .. } => None,
        }
    }
}

/// For callers that validate a scenario built in code (no file): the origin is `scenario`.
impl From<InvalidValue> for ScenarioError {
    fn from(error: InvalidValue) -> Self {
        ScenarioErrorKind::Invalid {
            origin: "scenario".to_owned(),
            error,
            line: None,
            set: None,
        }
        .into()
    }
}
