//! The file's place in the precedence, and what it refuses (the environment's place is tested
//! through the binaries, which can be given an environment: `tests/config_file.rs`).

use super::*;
use clap::Parser;

#[derive(Debug, Parser)]
struct Cli {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    Serve(ServeArgs),
    Other {
        #[arg(long, default_value_t = 1)]
        level: u32,
    },
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    name: String,
    #[arg(long, default_value_t = 8080, value_parser = clap::value_parser!(u16).range(1..))]
    port: u16,
    #[arg(long, default_value_t = 0.5)]
    ratio: f64,
    #[arg(long)]
    public: bool,
    #[arg(long, value_delimiter = ',')]
    connect: Vec<String>,
    #[arg(long)]
    limit: Option<u64>,
}

fn file(text: &str) -> tempfile::NamedTempFile {
    let f = tempfile::NamedTempFile::new().expect("temp file");
    std::fs::write(f.path(), text).expect("write config");
    f
}

fn serve(args: &[&str]) -> Result<ServeArgs, Error> {
    let argv = ["prog", "serve"].iter().chain(args).map(OsString::from);
    match try_parse_from::<Cli, _, _>(argv)?.command {
        Sub::Serve(s) => Ok(s),
        Sub::Other { .. } => panic!("parsed the wrong subcommand"),
    }
}

fn with_file(text: &str, args: &[&str]) -> Result<ServeArgs, Error> {
    let f = file(text);
    let path = f.path().to_str().expect("utf-8 temp path").to_owned();
    let mut all = vec!["--config", path.as_str()];
    all.extend_from_slice(args);
    serve(&all)
}

#[test]
fn the_file_fills_what_the_command_line_leaves() {
    let text =
        "name = \"north\"\nport = 9000\nratio = 0.25\npublic = true\nconnect = [\"tcp/a:1\", \"tcp/b:2\"]\nlimit = 7\n";
    let s = with_file(text, &[]).expect("file alone");
    assert_eq!((s.name.as_str(), s.port, s.ratio, s.public, s.limit), ("north", 9000, 0.25, true, Some(7)));
    assert_eq!(s.connect, ["tcp/a:1", "tcp/b:2"]);
    // A flag wins over the file, setting by setting; the file's other settings stay.
    let s = with_file(text, &["--port", "9100", "--connect", "tcp/c:3"]).expect("flags and file");
    assert_eq!((s.name.as_str(), s.port, s.connect.as_slice()), ("north", 9100, ["tcp/c:3".to_owned()].as_slice()));
    // Without a file, the defaults.
    let s = serve(&["--name", "x"]).expect("no file");
    assert_eq!((s.port, s.ratio, s.public, s.limit), (8080, 0.5, false, None));
    // A file that leaves a setting out leaves its default.
    let s = with_file("name = \"n\"\n", &[]).expect("partial file");
    assert_eq!((s.port, s.ratio), (8080, 0.5));
}

#[test]
fn refusals_name_the_key_and_its_line() {
    let cases: &[(&str, &str)] = &[
        ("name = \"n\"\n\nbogus = 1\n", ":3: unknown key `bogus`"),
        ("name = \"n\"\nretain_raw = 1\n", ":2: unknown key `retain_raw`"),
        ("public_x = true\n", "unknown key `public_x`"),
        ("level = 2\n", "unknown key `level`"),
        (
            "config = \"other.toml\"\n",
            "unknown key `config`: `settings serve` has no flag --config (it is not a setting)",
        ),
        ("help = true\n", "unknown key `help`"),
        ("name = \"n\"\npublic = \"yes\"\n", ":2: key `public`: expected true or false, found a string"),
        ("name = \"n\"\n[port]\nx = 1\n", ":2: key `port`: expected an integer, found a table"),
        ("name = true\n", ":1: key `name`: expected a string, found a boolean"),
        ("name = 1e3\n", ":1: key `name`: expected a string, found a float"),
        ("name = \"n\"\nport = 1.5\n", ":2: key `port`: expected an integer, found a float"),
        ("name = \"n\"\nport = \"9000\"\n", ":2: key `port`: expected an integer, found a string"),
        ("name = \"n\"\nratio = inf\n", ":2: key `ratio`: expected a finite number, found a float"),
        ("name = \"n\"\nratio = true\n", ":2: key `ratio`: expected a number, found a boolean"),
        ("name = \"n\"\nconnect = []\n", ":2: key `connect`: an empty list"),
        ("name = \"n\"\nconnect = [\"tcp/a:1\", true]\n", ":2: key `connect`: expected a string, found a boolean"),
        ("print-config = true\n", "unknown key `print-config`"),
        ("name = [\"a\", \"b\"]\n", "key `name`: expected a string, found an array"),
        ("name = \"n\"\nport = 0\n", ":2: key `port`: invalid value '0' for '--port <PORT>'"),
        ("name = \"n\"\nport = 70000\n", ":2: key `port`: invalid value '70000'"),
        ("name = \"n\"\nlimit = -1\n", ":2: key `limit`: invalid value '-1'"),
        ("name = \"n\"\nport = 1\nport = 2\n", "not TOML"),
        ("name = \n", "not TOML"),
    ];
    for (text, expected) in cases {
        let err = with_file(text, &[]).err().map(|e| e.to_string());
        assert!(
            err.as_deref().is_some_and(|e| e.contains(expected)),
            "file {text:?}: expected an error containing {expected:?}, got {err:?}"
        );
    }
}

#[test]
fn a_required_setting_may_come_from_the_file_and_is_required_still() {
    assert_eq!(with_file("name = \"from-file\"\n", &[]).expect("file").name, "from-file");
    let err = with_file("port = 9000\n", &[]).expect_err("no name anywhere");
    assert!(err.to_string().ends_with("sets no `name`, and no flag or environment variable gives it"), "{err}");
    let err = serve(&[]).expect_err("no file, no name");
    assert!(matches!(&err, Error::Cli(e) if e.kind() == clap::error::ErrorKind::MissingRequiredArgument), "{err}");
}

#[test]
fn a_missing_or_huge_file_is_refused() {
    let err = serve(&["--config", "/nonexistent/fleet.toml", "--name", "n"]).expect_err("missing file");
    assert!(err.to_string().contains("cannot read the configuration file /nonexistent/fleet.toml"), "{err}");
    let big = format!("name = \"{}\"\n", "x".repeat(MAX_FILE_BYTES as usize));
    let err = with_file(&big, &[]).expect_err("huge file");
    assert!(matches!(err, Error::TooLarge { .. }), "{err}");
}

#[test]
fn describe_says_where_each_value_came_from() {
    let f = file("name = \"north\"\nport = 9000\n");
    let argv = ["prog", "serve", "--config", f.path().to_str().expect("utf-8"), "--port", "9001", "--public"];
    let text = describe::<Cli>(argv.iter().map(OsString::from), Print::Settings).expect("describe");
    for line in [
        "name = \"north\"  # file",
        "# connect =  (not set)",
        "port = 9001  # flag",
        "ratio = 0.5  # default",
        "public = true  # flag",
        "# limit =  (not set)",
    ] {
        assert!(text.lines().any(|l| l == line), "expected the line {line:?} in:\n{text}");
    }
    // What describe prints is itself a file that gives the same settings.
    let again = file(
        &text
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.split("  #").next().unwrap_or(l))
            .collect::<Vec<_>>()
            .join("\n"),
    );
    let s = serve(&["--config", again.path().to_str().expect("utf-8")]).expect("described file parses");
    assert_eq!((s.name.as_str(), s.port, s.public), ("north", 9001, true));
}

#[test]
fn other_subcommands_and_help_are_untouched() {
    let m = try_parse_from::<Cli, _, _>(["prog", "other", "--level", "3"]).expect("other");
    assert!(matches!(m.command, Sub::Other { level: 3 }));
    let err = try_parse_from::<Cli, _, _>(["prog", "serve", "--help"]).expect_err("help");
    assert!(matches!(&err, Error::Cli(e) if e.kind() == clap::error::ErrorKind::DisplayHelp));
}

#[test]
fn an_example_is_a_commented_file_that_reads_back_the_same() {
    let argv = ["prog", "serve", "--name", "north", "--connect", "tcp/a:1"];
    let text = describe::<Cli>(argv.iter().map(OsString::from), Print::Example).expect("example");
    for line in [
        "name = \"north\"",
        "connect = [\"tcp/a:1\"]",
        "# port = 8080",
        "# ratio = 0.5",
        "# public = false",
        "# limit =",
    ] {
        assert!(text.lines().any(|l| l == line), "expected the line {line:?} in:\n{text}");
    }
    assert!(text.lines().all(|l| l.is_empty() || l.starts_with('#') || l.contains(" = ")), "{text}");
    let f = file(&text);
    let s = serve(&["--config", f.path().to_str().expect("utf-8")]).expect("the example parses");
    assert_eq!((s.name.as_str(), s.port, s.connect.as_slice()), ("north", 8080, ["tcp/a:1".to_owned()].as_slice()));
}

#[test]
fn text_that_looks_like_a_number_is_printed_as_text() {
    for name in ["007", "1.", ".5", "1e3", "inf", "12", "-3", "+4"] {
        let flag = format!("--name={name}");
        let argv = ["prog", "serve", flag.as_str()];
        let text = describe::<Cli>(argv.iter().map(OsString::from), Print::Settings).expect("describe");
        let line = text.lines().find(|l| l.starts_with("name = ")).expect("a name line");
        let value = line.trim_start_matches("name = ").split("  #").next().expect("value");
        let read: toml::Table = toml::from_str(&format!("name = {value}")).unwrap_or_else(|e| panic!("{line:?}: {e}"));
        let back = match &read["name"] {
            toml::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        assert_eq!(back, name, "{line:?} does not read back as {name:?}");
    }
}
