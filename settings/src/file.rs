//! One configuration file for a command whose flags clap defines: `--config FILE` names a TOML
//! file whose keys are the flags of the same (sub)command, without their dashes
//! (`retain-raw = 14` is `--retain-raw 14`). The flags stay the one definition of every setting,
//! its type, its check and its default; the file only supplies values.
//!
//! Precedence, per setting: a flag on the command line, then its environment variable, then the
//! file, then the default. A key that is not a flag of the command is refused with its name and
//! line, as is a value of the wrong shape; clap checks the values themselves as it checks a flag's,
//! and an error it finds in a file's value names the file and line.

use clap::parser::ValueSource;
use clap::{ArgAction, ArgMatches, Command};
use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The flag that names the file, in every command that takes one ([`crate::ConfigArgs`]).
pub const CONFIG_FLAG: &str = "config";
/// The flag that prints the settings instead of running.
pub const PRINT_FLAG: &str = "print_config";

/// Largest configuration file read: a file of every flag is a few kilobytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Flags that are never settings, by their long names.
const NOT_SETTINGS: &[&str] = &["config", "print-config", "help", "version"];

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Cli(#[from] clap::Error),
    #[error("cannot read the configuration file {}: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("the configuration file {} is larger than {MAX_FILE_BYTES} bytes", path.display())]
    TooLarge { path: PathBuf },
    #[error("{}: not TOML: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}:{line}: unknown key `{key}`: `{command}` has no flag --{key}{hint}", path.display())]
    UnknownKey { path: PathBuf, line: usize, key: String, command: String, hint: String },
    #[error("{} sets no {}, and no flag or environment variable gives it", path.display(), keys.join(", "))]
    Missing { path: PathBuf, keys: Vec<String> },
    #[error("{}:{line}: key `{key}`: {problem}", path.display())]
    BadValue { path: PathBuf, line: usize, key: String, problem: String },
}

/// Where a setting's value came from, strongest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Flag,
    Environment,
    File,
    Default,
}

impl Source {
    fn as_str(self) -> &'static str {
        match self {
            Source::Flag => "flag",
            Source::Environment => "environment",
            Source::File => "file",
            Source::Default => "default",
        }
    }
}

/// Parses the process's arguments as `C` with its configuration file. On error prints it and
/// exits as clap does (status 2); with `--print-config` prints the settings and exits.
pub fn parse<C: clap::Parser>() -> C {
    let argv: Vec<OsString> = std::env::args_os().collect();
    let exit = |e: Error| -> ! {
        match e {
            Error::Cli(e) => e.exit(),
            e => {
                eprintln!("error: {e}");
                std::process::exit(2)
            }
        }
    };
    if let Some(style) = print_asked(C::command(), &argv) {
        match describe::<C>(argv, style) {
            Ok(text) => {
                print!("{text}");
                std::process::exit(0)
            }
            Err(e) => exit(e),
        }
    }
    try_parse_from::<C, _, _>(argv).unwrap_or_else(|e| exit(e))
}

/// Whether `argv` asks its command to print its settings, and how.
fn print_asked(mut command: Command, argv: &[OsString]) -> Option<Print> {
    command.build();
    let m = command.clone().ignore_errors(true).try_get_matches_from(argv).ok()?;
    let (cmd, m) = deepest(&command, &m);
    cmd.get_arguments()
        .any(|a| a.get_id() == PRINT_FLAG)
        .then(|| m.try_get_one::<Print>(PRINT_FLAG).ok().flatten().copied())?
}

/// Parses `argv` as `C`, each setting the command line and the environment leave at its default
/// taken from the file `--config` names (if the command given takes one and it is given).
pub fn try_parse_from<C, I, T>(argv: I) -> Result<C, Error>
where
    C: clap::Parser,
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let resolved = resolve(C::command(), argv.into_iter().map(Into::into).collect(), false)?;
    Ok(C::from_arg_matches(&resolved.matches)?)
}

/// How [`describe`] prints the settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Print {
    /// Each setting's value and where it came from (flag, environment, file, default).
    #[default]
    Settings,
    /// A commented configuration file: each setting's help, the settings given set, the others
    /// at their defaults as comments (the packages' example files are written so).
    Example,
}

/// Every setting of the command `argv` gives, as the TOML a configuration file would hold (what
/// `--print-config` prints): settings without a value are comments.
pub fn describe<C: clap::Parser>(argv: impl IntoIterator<Item = OsString>, style: Print) -> Result<String, Error> {
    let argv: Vec<OsString> = argv.into_iter().collect();
    // An example may leave a required setting out: it is a comment the reader fills in.
    let resolved = resolve(C::command(), argv.clone(), style == Print::Example)?;
    let (cmd, m) = deepest(&resolved.command, &resolved.matches);
    let mut out = String::new();
    if style == Print::Example {
        let name = cmd.get_bin_name().unwrap_or(cmd.get_name());
        let program = resolved.command.get_name().to_owned();
        let args = argv.iter().skip(1).map(|a| shell_word(&a.to_string_lossy()));
        out += &format!("# Written by `{}`.\n", std::iter::once(program).chain(args).collect::<Vec<_>>().join(" "));
        out += &format!(
            "# Settings of `{name}`: each key is one of its flags without the dashes\n\
             # (`{name} --help`). A flag or an environment variable overrides the key; a key left\n\
             # out keeps its default, shown commented out. An unknown key is refused with its line.\n"
        );
    }
    for arg in settings(cmd) {
        let id = arg.get_id().as_str();
        let long = arg.get_long().unwrap_or(id);
        let source = if resolved.from_file.iter().any(|k| k == long) {
            Source::File
        } else {
            match m.value_source(id) {
                Some(ValueSource::CommandLine) => Source::Flag,
                Some(ValueSource::EnvVariable) => Source::Environment,
                _ => Source::Default,
            }
        };
        let values: Vec<String> =
            m.get_raw(id).map(|raw| raw.map(|v| v.to_string_lossy().into_owned()).collect()).unwrap_or_default();
        let is_flag = matches!(arg.get_action(), ArgAction::SetTrue | ArgAction::SetFalse);
        let value = if is_flag {
            Some(m.get_flag(id).to_string())
        } else if matches!(arg.get_action(), ArgAction::Append) {
            (!values.is_empty())
                .then(|| format!("[{}]", values.iter().map(|v| toml_string(v)).collect::<Vec<_>>().join(", ")))
        } else {
            values.first().map(|v| toml_string(v))
        };
        let line = match (style, value) {
            (Print::Settings, Some(v)) => format!("{long} = {v}  # {}", source.as_str()),
            (Print::Settings, None) => format!("# {long} =  (not set)"),
            (Print::Example, Some(v)) if source != Source::Default => format!("{long} = {v}"),
            (Print::Example, Some(v)) => format!("# {long} = {v}"),
            (Print::Example, None) => format!("# {long} ="),
        };
        if style == Print::Example {
            out.push('\n');
            let help = arg.get_long_help().or(arg.get_help()).map(|h| h.to_string()).unwrap_or_default();
            for text in wrap(&help, 96) {
                out += &format!("# {text}\n");
            }
            if let Some(env) = arg.get_env() {
                out += &format!("# (environment: {})\n", env.to_string_lossy());
            }
        }
        writeln!(out, "{line}").expect("writing to a String cannot fail");
    }
    Ok(out)
}

/// `word` as a POSIX shell reads it back.
fn shell_word(word: &str) -> String {
    let plain = !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:=,@%+".contains(c));
    if plain { word.to_owned() } else { format!("'{}'", word.replace('\'', "'\\''")) }
}

/// `text`'s words in lines of at most `width` characters (a longer word has a line of its own).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for paragraph in text.lines() {
        let mut line = String::new();
        for word in paragraph.split_whitespace() {
            if !line.is_empty() && line.len() + 1 + word.len() > width {
                lines.push(std::mem::take(&mut line));
            }
            if !line.is_empty() {
                line.push(' ');
            }
            line += word;
        }
        lines.push(line);
    }
    lines
}

/// A value as a file would spell it: a number bare, anything else a TOML string (the file's
/// values reach clap as text either way, so both read back the same).
fn toml_string(v: &str) -> String {
    let read_back = toml::from_str::<toml::Table>(&format!("v = {v}")).ok().and_then(|t| t.get("v").cloned());
    let number = matches!(&read_back, Some(toml::Value::Integer(i)) if i.to_string() == v)
        || matches!(&read_back, Some(toml::Value::Float(f)) if f.is_finite() && f.to_string() == v);
    if number { v.to_owned() } else { toml::Value::String(v.to_owned()).to_string() }
}

struct Resolved {
    command: Command,
    matches: ArgMatches,
    /// The keys the file supplied (the flags' long names).
    from_file: Vec<String>,
}

/// The matches of `argv` with the file's settings in; `lenient` leaves out clap's checks (a
/// required flag missing) but for the file's own.
fn resolve(mut command: Command, argv: Vec<OsString>, lenient: bool) -> Result<Resolved, Error> {
    // Built, so that global flags (the log's) are flags of every subcommand, and so settings.
    command.build();
    // A first look, errors aside (a required flag may be in the file): which subcommand, which
    // file, and which settings the command line or environment already give.
    let first = match command.clone().ignore_errors(true).try_get_matches_from(&argv) {
        Ok(m) => m,
        // --help, --version and the like: clap's own answer.
        Err(_) => {
            return Ok(Resolved { matches: command.clone().try_get_matches_from(&argv)?, command, from_file: vec![] });
        }
    };
    let (cmd, m) = deepest(&command, &first);
    let takes_file = cmd.get_arguments().any(|a| a.get_id() == CONFIG_FLAG);
    let file = takes_file.then(|| m.try_get_one::<PathBuf>(CONFIG_FLAG).ok().flatten().cloned()).flatten();
    let Some(path) = file else {
        let matches = command.clone().ignore_errors(lenient).try_get_matches_from(&argv)?;
        return Ok(Resolved { matches, command, from_file: vec![] });
    };
    let text = read(&path)?;
    let entries = entries(&path, &text)?;
    let mut extra = Vec::new();
    let mut from_file = Vec::new();
    let mut lines = Vec::new();
    for entry in &entries {
        let Some(arg) = settings(cmd).find(|a| a.get_long() == Some(entry.key.as_str())) else {
            return Err(unknown_key(&path, cmd, entry));
        };
        let id = arg.get_id().as_str();
        // An environment variable set to nothing (`FLEET_DB=` in a unit file) does not hide the file.
        let env_set = arg.get_env().and_then(std::env::var_os).is_some_and(|v| !v.is_empty());
        let given = match m.value_source(id) {
            Some(ValueSource::CommandLine) => true,
            Some(ValueSource::EnvVariable) => env_set,
            _ => false,
        };
        if given {
            continue;
        }
        let flag = format!("--{}", entry.key);
        let before = extra.len();
        match (arg.get_action(), &entry.value) {
            (ArgAction::SetTrue, toml::Value::Boolean(on)) => {
                if *on {
                    extra.push(OsString::from(&flag));
                }
            }
            (ArgAction::SetTrue, other) => {
                return Err(bad_value(&path, entry, format!("expected true or false, found {}", kind(other))));
            }
            (ArgAction::Append, toml::Value::Array(items)) if items.is_empty() => {
                return Err(bad_value(&path, entry, "an empty list: leave the key out for the default".into()));
            }
            (ArgAction::Append, toml::Value::Array(items)) => {
                for item in items {
                    extra.push(OsString::from(format!("{flag}={}", scalar(&path, entry, arg, item)?)));
                }
            }
            (ArgAction::Set | ArgAction::Append, value) => {
                extra.push(OsString::from(format!("{flag}={}", scalar(&path, entry, arg, value)?)));
            }
            (action, _) => {
                return Err(bad_value(&path, entry, format!("--{} ({action:?}) cannot be set from a file", entry.key)));
            }
        }
        lines.extend(std::iter::repeat_n((entry.key.clone(), entry.line), extra.len() - before));
        from_file.push(entry.key.clone());
    }
    // The file's values go where the command line's would, after the subcommand's own flags (and
    // before a `--` that ends them).
    let mut argv = argv;
    let at = argv.iter().position(|a| a == "--").unwrap_or(argv.len());
    argv.splice(at..at, extra);
    let matches =
        command.clone().ignore_errors(lenient).try_get_matches_from(&argv).map_err(|e| in_file(&path, &lines, e))?;
    Ok(Resolved { command, matches, from_file })
}

/// The subcommand the matches end in, and its matches.
fn deepest<'a>(mut cmd: &'a Command, mut m: &'a ArgMatches) -> (&'a Command, &'a ArgMatches) {
    while let Some((name, sub_m)) = m.subcommand() {
        match cmd.find_subcommand(name) {
            Some(sub) => (cmd, m) = (sub, sub_m),
            None => break,
        }
    }
    (cmd, m)
}

/// The command's flags that a file may set: named, not positional, not --help or --config.
fn settings(cmd: &Command) -> impl Iterator<Item = &clap::Arg> {
    cmd.get_arguments().filter(|a| a.get_long().is_some_and(|long| !NOT_SETTINGS.contains(&long)))
}

fn read(path: &Path) -> Result<String, Error> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).map_err(|source| Error::Read { path: path.into(), source })?;
    let mut text = String::new();
    file.take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(|source| Error::Read { path: path.into(), source })?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(Error::TooLarge { path: path.into() });
    }
    Ok(text)
}

struct Entry {
    key: String,
    line: usize,
    value: toml::Value,
}

/// The file's top-level keys in order, each with its line.
fn entries(path: &Path, text: &str) -> Result<Vec<Entry>, Error> {
    let syntax = |e: toml::de::Error| Error::Syntax { path: path.into(), message: e.to_string().trim_end().to_owned() };
    let spans = toml::de::DeTable::parse(text).map_err(syntax)?;
    let values: toml::Table = toml::from_str(text).map_err(syntax)?;
    let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
    let mut entries: Vec<Entry> = spans
        .get_ref()
        .iter()
        .map(|(key, _)| {
            let name = key.get_ref().to_string();
            Entry { line: line_of(key.span().start), value: values[&name].clone(), key: name }
        })
        .collect();
    entries.sort_by_key(|e| e.line);
    Ok(entries)
}

/// What a flag's values are, as far as a file's value must match: text, a whole number, any
/// number, or something its own parser reads (`forever` or a number of days, an address, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Text,
    Integer,
    Number,
    Parsed,
}

fn shape(arg: &clap::Arg) -> Shape {
    use std::any::TypeId;
    let t = arg.get_value_parser().type_id();
    let any = |ids: &[TypeId]| ids.iter().any(|id| t == *id);
    if any(&[TypeId::of::<String>(), TypeId::of::<PathBuf>(), TypeId::of::<OsString>()]) {
        Shape::Text
    } else if any(&[
        TypeId::of::<u8>(),
        TypeId::of::<u16>(),
        TypeId::of::<u32>(),
        TypeId::of::<u64>(),
        TypeId::of::<usize>(),
        TypeId::of::<i8>(),
        TypeId::of::<i16>(),
        TypeId::of::<i32>(),
        TypeId::of::<i64>(),
        TypeId::of::<isize>(),
    ]) {
        Shape::Integer
    } else if any(&[TypeId::of::<f32>(), TypeId::of::<f64>()]) {
        Shape::Number
    } else {
        Shape::Parsed
    }
}

/// A single value as the command line would spell it, if it has the flag's shape.
fn scalar(path: &Path, entry: &Entry, arg: &clap::Arg, value: &toml::Value) -> Result<String, Error> {
    let refuse = |expected: &str| Err(bad_value(path, entry, format!("expected {expected}, found {}", kind(value))));
    match (shape(arg), value) {
        (_, toml::Value::Float(f)) if !f.is_finite() => refuse("a finite number"),
        (Shape::Text | Shape::Parsed, toml::Value::String(s)) => Ok(s.clone()),
        (Shape::Text, _) => refuse("a string"),
        (Shape::Integer | Shape::Parsed, toml::Value::Integer(i)) => Ok(i.to_string()),
        (Shape::Integer, _) => refuse("an integer"),
        (Shape::Number, toml::Value::Integer(i)) => Ok(i.to_string()),
        (Shape::Number | Shape::Parsed, toml::Value::Float(f)) => Ok(f.to_string()),
        (Shape::Number, _) => refuse("a number"),
        (Shape::Parsed, toml::Value::Boolean(b)) => Ok(b.to_string()),
        (Shape::Parsed, _) => refuse("a string, number or boolean"),
    }
}

fn kind(value: &toml::Value) -> &'static str {
    match value {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a float",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table (settings are top-level keys)",
    }
}

fn bad_value(path: &Path, entry: &Entry, problem: String) -> Error {
    Error::BadValue { path: path.into(), line: entry.line, key: entry.key.clone(), problem }
}

fn unknown_key(path: &Path, cmd: &Command, entry: &Entry) -> Error {
    let dashed = entry.key.replace('_', "-");
    let hint = if entry.value.is_table() {
        " (settings are top-level keys, not tables)".to_owned()
    } else if NOT_SETTINGS.contains(&entry.key.as_str()) {
        " (it is not a setting)".to_owned()
    } else if dashed != entry.key && settings(cmd).any(|a| a.get_long() == Some(dashed.as_str())) {
        format!(" (did you mean `{dashed}`?)")
    } else {
        String::new()
    };
    Error::UnknownKey {
        path: path.into(),
        line: entry.line,
        key: entry.key.clone(),
        command: cmd.get_bin_name().unwrap_or(cmd.get_name()).to_owned(),
        hint,
    }
}

/// A value clap refused, said as the file's: clap names the flag, the file's key and line are ours.
fn in_file(path: &Path, lines: &[(String, usize)], e: clap::Error) -> Error {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    if e.kind() == ErrorKind::MissingRequiredArgument
        && let Some(ContextValue::Strings(missing)) = e.get(ContextKind::InvalidArg)
    {
        let keys = missing
            .iter()
            .map(|m| format!("`{}`", m.trim_start_matches("--").split([' ', '=']).next().unwrap_or(m)))
            .collect();
        return Error::Missing { path: path.into(), keys };
    }
    let flag = match e.get(ContextKind::InvalidArg) {
        Some(ContextValue::String(s)) => s.clone(),
        _ => return Error::Cli(e),
    };
    let named = |key: &str| {
        let long = format!("--{key}");
        flag == long || flag.starts_with(&format!("{long} ")) || flag.starts_with(&format!("{long}="))
    };
    match lines.iter().find(|(key, _)| named(key)) {
        Some((key, line)) => Error::BadValue {
            path: path.into(),
            line: *line,
            key: key.clone(),
            problem: e.render().to_string().lines().next().unwrap_or_default().trim_start_matches("error: ").to_owned(),
        },
        None => Error::Cli(e),
    }
}

#[cfg(test)]
#[path = "file_tests.rs"]
mod tests;
