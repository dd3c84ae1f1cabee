//! `fleet-server`: serves the fleet, and the commands that run beside it (tokens, PKI, database,
//! benchmarks). The demo, which adds simulated robots, is `fleet-demo` (crate `demo`).

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use server::bench::IngestBench;
use server::db::retention::{Keep, Retention};
use server::ingest::{ClockWindow, IngestOptions};
use server::serve::{self, ServeOptions};
use std::net::SocketAddr;
use std::path::PathBuf;

/// The fleet-energy server: Zenoh ingest into SQLite, REST API, dashboard.
#[derive(Debug, Parser)]
#[command(name = "fleet-server", version = server::VERSION, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    log: settings::log::LogArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve the fleet: subscribe over Zenoh, store in SQLite, serve HTTP.
    Serve(ServeArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Bearer tokens.
    #[command(subcommand)]
    Token(TokenCommand),
    /// The database file.
    #[command(subcommand)]
    Db(DbCommand),
    /// The fleet's certificate authority.
    #[command(subcommand)]
    Pki(PkiCommand),
    /// Robots' identities.
    #[command(subcommand)]
    Robot(RobotCommand),
    /// Runs a site's Zenoh router: the site's robots connect to it, and it to the server, with the
    /// file `pki router` wrote (mutual TLS, the site's access control). It reopens its session
    /// when the file changes or on SIGHUP.
    Router {
        /// The site (`pki router SITE`): the file's certificate must be its router's.
        #[arg(long)]
        site: String,
        /// The router's Zenoh file.
        #[arg(long)]
        zenoh_config: PathBuf,
    },
    /// Prints the OpenAPI document `serve` serves at `/api/v1/openapi.json` (to generate a client
    /// without a running server).
    Openapi,
    /// Prints the manual page (roff), as the package installs it.
    #[command(hide = true)]
    Manpage,
}

#[derive(Debug, Subcommand)]
enum PkiCommand {
    /// Makes a fleet CA, the server's certificate and its Zenoh configuration (mutual TLS), in DIR.
    Init {
        /// Directory for the PKI (created; an existing CA there is never overwritten).
        #[arg(long, env = "FLEET_PKI")]
        dir: PathBuf,
        /// A host name or IP address robots reach the server by (repeatable).
        #[arg(long = "name", default_values_t = ["localhost".to_owned(), "127.0.0.1".to_owned()])]
        names: Vec<String>,
        /// The endpoint the server listens on with mutual TLS: `quic/HOST:PORT` (the default's
        /// protocol) or `tls/HOST:PORT` (TLS over TCP, unsound under load in Zenoh 1.10: see
        /// BENCHMARKS.md).
        #[arg(long, default_value = server::pki::DEFAULT_LISTEN)]
        listen: String,
    },
    /// Makes a site's router: its certificates and its Zenoh file (`fleet-server router`),
    /// listening for the site's robots and connecting to the server. Run again, it rewrites the
    /// file (new endpoints) and keeps the certificates unless `--renew`.
    Router {
        /// The site's name (`[a-z0-9-]{1,64}`): its router's certificates are `router.SITE.N`'s.
        site: String,
        /// The PKI directory (`pki init`).
        #[arg(long, env = "FLEET_PKI")]
        dir: PathBuf,
        /// Where to write the router's Zenoh file (mode 0600: it holds the router's keys);
        /// enrolling, moving or revoking the site's robots rewrites it here.
        #[arg(long)]
        out: PathBuf,
        /// The endpoint the router listens on for the site's robots (`quic/HOST:PORT` or
        /// `tls/HOST:PORT`); robots enrolled at the site connect to it unless told.
        #[arg(long)]
        listen: String,
        /// The server's endpoint the router connects to (default: the one the server listens on).
        #[arg(long)]
        connect: Option<String>,
        /// A host name or IP address the site's robots reach the router by (repeatable).
        #[arg(long = "name", default_values_t = ["localhost".to_owned(), "127.0.0.1".to_owned()])]
        names: Vec<String>,
        /// Issues the router's next generation of certificates: the old ones are shut out, and
        /// the site's robots are enrolled again.
        #[arg(long)]
        renew: bool,
    },
}

#[derive(Debug, Subcommand)]
enum RobotCommand {
    /// Issues a robot's certificate and writes its ready Zenoh configuration
    /// (`fleet-agent run --zenoh-config FILE`).
    Enroll {
        /// The robot's id: its certificate's common name.
        robot_id: String,
        /// The PKI directory (`pki init`).
        #[arg(long, env = "FLEET_PKI")]
        dir: PathBuf,
        /// Where to write the robot's Zenoh configuration (mode 0600: it holds the robot's key).
        #[arg(long)]
        out: PathBuf,
        /// The site whose router the robot connects to (`pki router SITE`). Enrolling again at
        /// another site moves the robot (its history stays one); without, it stays where it is.
        #[arg(long, conflicts_with = "direct")]
        site: Option<String>,
        /// Connects the robot to the server itself, leaving its site if it had one.
        #[arg(long)]
        direct: bool,
        /// The TLS endpoint the robot connects to (default: its site's router's, or the one the
        /// server listens on).
        #[arg(long)]
        connect: Option<String>,
        /// Days the certificate is valid (enroll again before it ends to rotate it).
        #[arg(long, default_value_t = server::pki::LEAF_VALIDITY_DAYS, value_parser = clap::value_parser!(u32).range(1..=3650))]
        valid_days: u32,
    },
    /// Revokes a robot: a running server stops admitting it within seconds, without a restart
    /// (its Zenoh access control is rewritten and reloaded). The id is never enrolled again.
    Revoke {
        /// The robot's id.
        robot_id: String,
        /// The PKI directory (`pki init`).
        #[arg(long, env = "FLEET_PKI")]
        dir: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum DbCommand {
    /// Runs SQLite's full integrity check (a scan of the whole file; `serve` runs it at start).
    Check {
        /// SQLite database URL.
        #[arg(long, env = "FLEET_DB", default_value = server::db::DEFAULT_URL)]
        db: String,
    },
    /// Deletes now what retention no longer keeps (`serve` does it hourly); safe while `serve`
    /// runs: small transactions, paced.
    Prune {
        /// SQLite database URL.
        #[arg(long, env = "FLEET_DB", default_value = server::db::DEFAULT_URL)]
        db: String,
        #[command(flatten)]
        retention: RetentionArgs,
        /// The oldest message the running server takes, seconds (its --max-sample-age-s): the
        /// retention must be longer.
        #[arg(long, env = "FLEET_MAX_SAMPLE_AGE_S", default_value_t = ClockWindow::default().max_behind.as_secs())]
        max_sample_age_s: u64,
    },
    /// Copies the database to FILE while `serve` runs: every row committed before the copy began,
    /// checked, then renamed over FILE. Restore: `serve --db sqlite://FILE`.
    Backup {
        /// SQLite database URL.
        #[arg(long, env = "FLEET_DB", default_value = server::db::DEFAULT_URL)]
        db: String,
        /// The backup file (replaced whole once the new copy is checked).
        #[arg(long)]
        to: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum TokenCommand {
    /// Make a token, print it once, store only its hash.
    Add {
        /// Who the token is for.
        name: String,
        /// `viewer` (reads) or `operator` (reads and configuration changes).
        #[arg(long)]
        role: String,
        /// The tokens file.
        #[arg(long, env = "FLEET_TOKENS", default_value = "fleet-tokens.jsonl")]
        tokens: PathBuf,
    },
    /// Revoke a token: a running server stops accepting it within a second (or at once on SIGHUP).
    Remove {
        /// Whose token.
        name: String,
        /// The tokens file.
        #[arg(long, env = "FLEET_TOKENS", default_value = "fleet-tokens.jsonl")]
        tokens: PathBuf,
    },
    /// List the tokens' names and roles.
    List {
        /// The tokens file.
        #[arg(long, env = "FLEET_TOKENS", default_value = "fleet-tokens.jsonl")]
        tokens: PathBuf,
    },
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    #[command(flatten)]
    settings: settings::ConfigArgs,
    /// SQLite database URL.
    #[arg(long, env = "FLEET_DB", default_value = server::db::DEFAULT_URL)]
    db: String,
    /// HTTP address to bind.
    #[arg(long, env = "FLEET_HTTP", default_value = "127.0.0.1:8080")]
    http: SocketAddr,
    #[command(flatten)]
    zenoh: session::ZenohArgs,
    /// Messages the ingest queue holds before applying back-pressure.
    #[arg(long, default_value_t = IngestOptions::default().queue_capacity)]
    queue_capacity: usize,
    /// The tokens file (`fleet-server token add` writes it).
    #[arg(long, env = "FLEET_TOKENS", default_value = "fleet-tokens.jsonl")]
    tokens: PathBuf,
    /// Allow reads without a token (writes still need an operator token).
    #[arg(long, env = "FLEET_PUBLIC_READ")]
    public_read: bool,
    /// Oldest message accepted, seconds before the server's clock (a robot's cache replayed
    /// after an outage is this old at most).
    #[arg(long, env = "FLEET_MAX_SAMPLE_AGE_S", default_value_t = ClockWindow::default().max_behind.as_secs())]
    max_sample_age_s: u64,
    /// Furthest ahead of the server's clock a message may be dated, seconds.
    #[arg(long, env = "FLEET_MAX_CLOCK_AHEAD_S", default_value_t = ClockWindow::default().max_ahead.as_secs())]
    max_clock_ahead_s: u64,
    /// Largest size the ingest lets the database grow to, bytes (default: the disk is the limit).
    /// Past it the ingest waits, `/readyz` is 503 and says why; nothing is dropped.
    #[arg(long, env = "FLEET_MAX_DB_BYTES")]
    max_db_bytes: Option<u64>,
    /// Mark the login cookie `Secure` (set when the dashboard is served over HTTPS, for example
    /// behind a TLS-terminating proxy).
    #[arg(long, env = "FLEET_SECURE_COOKIE")]
    secure_cookie: bool,
    /// Allow Zenoh to listen without mutual TLS on an address other than loopback. Anyone who reaches it
    /// can then publish as any robot; the server warns at start and on `/readyz`.
    #[arg(long, env = "FLEET_INSECURE")]
    insecure: bool,
    /// HTTP connections open at once (default: half the open-file limit, which `serve` raises to
    /// its hard limit, at most 4096). At the cap a new connection closes the oldest idle one.
    #[arg(long, env = "FLEET_HTTP_MAX_CONNECTIONS", value_parser = clap::value_parser!(u32).range(1..))]
    http_max_connections: Option<u32>,
    /// Longest an HTTP client may take to send a request head, or stay idle between requests, seconds.
    #[arg(long, env = "FLEET_HTTP_HEADER_TIMEOUT_S", default_value_t = server::http::listener::HEADER_READ_TIMEOUT.as_secs(), value_parser = clap::value_parser!(u64).range(1..=3600))]
    http_header_timeout_s: u64,
    /// A TOML file of the fleet's plausible readings (`max_power_w`, `max_speed_mps`,
    /// `max_period_ms`, `period_overrun`, `max_event_rate`, `max_entropy_bits`, `max_j_per_m`,
    /// `max_energy_total_j`, `max_distance_total_m`); a bound it omits keeps its default (2 kW,
    /// 20 m/s, ...). A message outside them is refused and counted.
    #[arg(long, env = "FLEET_PLAUSIBLE")]
    plausible: Option<PathBuf>,
    /// Messages per second one robot identity may send (ten seconds of it at once); beyond,
    /// its messages are refused and counted (`fleet_ingest_over_quota_total`).
    #[arg(long, env = "FLEET_ROBOT_MESSAGES_PER_S", default_value_t = server::ingest::quota::Quota::default().messages_per_s)]
    robot_messages_per_s: f64,
    /// Payload bytes per second one robot identity may send (ten seconds of it at once).
    #[arg(long, env = "FLEET_ROBOT_BYTES_PER_S", default_value_t = server::ingest::quota::Quota::default().bytes_per_s)]
    robot_bytes_per_s: f64,
    #[command(flatten)]
    retention: RetentionArgs,
    /// Robots seen in the last hour beyond which `/metrics` gives each per-robot metric as one
    /// robot="(fleet)" series (sum or mean) instead of one per robot; 0: always fleet-wide.
    #[arg(long, env = "FLEET_METRICS_MAX_ROBOTS", default_value_t = server::http::ops::MetricsScope::default().max_robots)]
    metrics_max_robots: usize,
}

/// What is kept of the raw rows (the rollups reports read, and the audit, are kept for ever).
#[derive(Debug, Clone, clap::Args)]
struct RetentionArgs {
    /// Days raw telemetry is kept, or `forever`; older rows are pruned hourly (each robot keeps
    /// its newest sample). Longer than --max-sample-age-s.
    #[arg(long, env = "FLEET_RETAIN_RAW", default_value_t = Retention::default().raw)]
    retain_raw: Keep,
    /// Days probes, events, presence transitions and set-aside messages are kept, or `forever`.
    #[arg(long, env = "FLEET_RETAIN_EVENTS", default_value_t = Retention::default().events)]
    retain_events: Keep,
}

impl RetentionArgs {
    fn retention(&self) -> Retention {
        Retention { raw: self.retain_raw, events: self.retain_events }
    }
}

impl ServeArgs {
    /// The HTTP limits, after raising the open-file limit they are sized from.
    fn http_limits(&self) -> Result<server::http::HttpLimits> {
        let fds = server::http::listener::raise_fd_limit().context("raising the open-file limit")?;
        let mut limits = server::http::HttpLimits::for_fd_limit(fds);
        if let Some(asked) = self.http_max_connections {
            let asked = asked as usize;
            if asked > limits.max_connections {
                tracing::warn!(
                    asked,
                    fds,
                    cap = limits.max_connections,
                    "--http-max-connections above what the open-file limit allows: capped"
                );
            }
            limits.max_connections = asked.min(limits.max_connections);
        }
        limits.header_read_timeout = std::time::Duration::from_secs(self.http_header_timeout_s);
        Ok(limits)
    }

    /// The per-robot quota.
    fn quota(&self) -> Result<server::ingest::quota::Quota> {
        for (flag, v) in
            [("--robot-messages-per-s", self.robot_messages_per_s), ("--robot-bytes-per-s", self.robot_bytes_per_s)]
        {
            if !(v.is_finite() && v > 0.0) {
                bail!("{flag} must be a finite number above 0, got {v}");
            }
        }
        Ok(server::ingest::quota::Quota {
            messages_per_s: self.robot_messages_per_s,
            bytes_per_s: self.robot_bytes_per_s,
            ..Default::default()
        })
    }

    /// The fleet's plausible readings: the file's, or the defaults.
    fn plausible(&self) -> Result<proto::plausible::Plausible> {
        let Some(path) = &self.plausible else { return Ok(Default::default()) };
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let bounds: proto::plausible::Plausible =
            toml::from_str(&text).with_context(|| format!("{}: not a table of plausible bounds", path.display()))?;
        bounds.check().map_err(anyhow::Error::msg).with_context(|| path.display().to_string())?;
        tracing::info!(?bounds, file = %path.display(), "plausible readings");
        Ok(bounds)
    }

    fn options(&self) -> Result<ServeOptions> {
        let tokens = server::auth::Tokens::load(&self.tokens)?;
        if tokens.is_empty() && !self.public_read {
            tracing::warn!(file = %self.tokens.display(), "no tokens: every request will be refused; add one with `fleet-server token add NAME --role operator`");
        }
        Ok(ServeOptions {
            tokens: std::sync::Arc::new(tokens),
            public_read: self.public_read,
            db_url: self.db.clone(),
            http: self.http,
            zenoh: self.zenoh.options(),
            ingest: IngestOptions {
                queue_capacity: self.queue_capacity,
                window: ClockWindow {
                    max_behind: std::time::Duration::from_secs(self.max_sample_age_s),
                    max_ahead: std::time::Duration::from_secs(self.max_clock_ahead_s),
                },
                max_db_bytes: self.max_db_bytes,
                plausible: self.plausible()?,
                quota: self.quota()?,
                ..IngestOptions::default()
            },
            secure_cookie: self.secure_cookie,
            insecure: self.insecure,
            http_limits: self.http_limits()?,
            retention: self.retention.retention(),
            metrics: server::http::ops::MetricsScope { max_robots: self.metrics_max_robots },
        })
    }
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// N simulated publishers over loopback Zenoh into a fresh database.
    Ingest(IngestArgs),
    /// API latency on a generated database (default ten million telemetry rows).
    Api(ApiArgs),
}

#[derive(Debug, clap::Args)]
struct ApiArgs {
    /// Telemetry rows to generate, spread over the last day.
    #[arg(long, default_value_t = 10_000_000)]
    rows: usize,
    /// Robots they belong to.
    #[arg(long, default_value_t = 100)]
    robots: usize,
    /// Days of history in the rollups (the last one also as raw rows).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=3650))]
    days: u32,
    /// Keep the database at FILE: generated there when absent, served as it is when present.
    #[arg(long)]
    db: Option<PathBuf>,
    /// Requests per route.
    #[arg(long, default_value_t = 200)]
    requests: usize,
    /// Directory for the generated database (default: a temporary one).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct IngestArgs {
    /// Number of simulated robots.
    #[arg(long, default_value_t = 1000)]
    robots: usize,
    /// Telemetry rate per robot (Hz).
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// Publishing time (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Zenoh sessions the publishers are spread over.
    #[arg(long, default_value_t = 2)]
    sessions: usize,
    /// Plain publishers instead of the agents' advanced ones (no cache, no miss detection).
    #[arg(long)]
    plain: bool,
    /// The simulated robots join as Zenoh clients of the server instead of peers.
    #[arg(long)]
    client: bool,
    /// Run the server's session as a Zenoh peer instead of a router (`serve`'s default), to
    /// compare the two.
    #[arg(long)]
    server_peer: bool,
    /// Mutual TLS with a fleet PKI and its access control (made in the bench's directory), as
    /// `serve --zenoh-config` runs it, instead of plain TCP.
    #[arg(long, conflicts_with = "quic")]
    tls: bool,
    /// The same over QUIC (`quic/` endpoints) instead of TLS over TCP.
    #[arg(long)]
    quic: bool,
    /// Write this many raw telemetry rows of a 30-day history older than the retention first,
    /// and prune them while the robots publish (the writer's latency and loss beside pruning).
    #[arg(long, default_value_t = 0)]
    prune_rows: usize,
    /// With --prune-rows: write the history but do not prune it (the same ingest beside a month
    /// of history, without pruning).
    #[arg(long, requires = "prune_rows")]
    keep_history: bool,
    /// Site routers (`fleet-server router`, each a process of its own) the publishing sessions
    /// connect through, in turn, with the PKI's sites and access control; needs --tls or --quic.
    #[arg(long, default_value_t = 0)]
    routers: usize,
    /// Robots the server has never heard of, as at a fleet's first start, so that each robot's
    /// keys are declared at its first sample; by default the robots are in the server's database
    /// already, as after a restart of the server.
    #[arg(long)]
    new_fleet: bool,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> Result<()> {
    let cli: Cli = settings::parse();
    server::logging::init(&cli.log);
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    rt.block_on(async move {
        match cli.command {
            Command::Serve(args) => {
                let running = serve::start(&args.options()?).await.context("starting the server")?;
                serve::signal().await;
                running.stop().await;
                Ok(())
            }
            Command::Token(TokenCommand::Add { name, role, tokens }) => {
                let role: server::auth::Role = role.parse()?;
                let mut store = server::auth::Tokens::load(&tokens)?;
                let token = store.add(&name, role)?;
                println!("{token}");
                eprintln!("token {name:?} ({role:?}) added to {}; it is shown only now", tokens.display());
                Ok(())
            }
            Command::Token(TokenCommand::Remove { name, tokens }) => {
                let mut store = server::auth::Tokens::load(&tokens)?;
                store.remove(&name)?;
                eprintln!(
                    "token {name:?} removed from {}; a running server refuses it within a second",
                    tokens.display()
                );
                Ok(())
            }
            Command::Token(TokenCommand::List { tokens }) => {
                for (name, role) in server::auth::Tokens::load(&tokens)?.list() {
                    println!("{name}\t{role:?}");
                }
                Ok(())
            }
            Command::Manpage => {
                use std::io::Write as _;
                std::io::stdout().write_all(&settings::manual_page::<Cli>()?)?;
                Ok(())
            }
            Command::Openapi => {
                println!("{}", server::http::api().1.to_pretty_json().context("writing the OpenAPI document")?);
                Ok(())
            }
            Command::Pki(PkiCommand::Init { dir, names, listen }) => {
                let pki = server::pki::PkiDir::new(&dir);
                pki.init(&names, &listen).context("making the fleet PKI")?;
                println!("fleet CA and server certificate in {}", dir.display());
                println!("serve with: fleet-server serve --zenoh-config {}", pki.server_config().display());
                Ok(())
            }
            Command::Robot(RobotCommand::Enroll { robot_id, dir, out, site, direct, connect, valid_days }) => {
                let pki = server::pki::PkiDir::new(&dir);
                // Enrolling again (a rotation) keeps the robot at its site unless told.
                let site = match (site, direct) {
                    (Some(site), _) => Some(site),
                    (None, true) => None,
                    (None, false) => pki.site_of(&robot_id)?,
                };
                let connect = match (connect, &site) {
                    (Some(c), _) => c,
                    (None, Some(site)) => pki.router_endpoint(site)?,
                    (None, None) => pki.server_endpoint()?,
                };
                pki.enroll_at(&robot_id, site.as_deref(), &connect, &out, valid_days)
                    .with_context(|| format!("enrolling {robot_id}"))?;
                if let Some(site) = &site {
                    eprintln!("the router of {site} admits it once it has its rewritten file");
                }
                println!("{robot_id} enrolled: fleet-agent run --robot-id {robot_id} --zenoh-config {}", out.display());
                eprintln!("a server running with {} admits it within seconds", pki.server_config().display());
                Ok(())
            }
            Command::Pki(PkiCommand::Router { site, dir, out, listen, connect, names, renew }) => {
                let pki = server::pki::PkiDir::new(&dir);
                let connect = match connect {
                    Some(c) => c,
                    None => pki.server_endpoint()?,
                };
                pki.router(&site, (&listen, &connect), &names, &out, renew)
                    .with_context(|| format!("making the router of site {site}"))?;
                println!("router of {site}: fleet-server router --site {site} --zenoh-config {}", out.display());
                eprintln!(
                    "enroll its robots with: fleet-server robot enroll ID --site {site} --dir {} --out FILE",
                    dir.display()
                );
                Ok(())
            }
            Command::Router { site, zenoh_config } => {
                let router = server::bus::router::Router::open(&site, &zenoh_config)
                    .await
                    .with_context(|| format!("opening the router of site {site}"))?;
                tracing::info!(site, listening = ?router.locators().await, "site router running");
                router.run(serve::signal()).await?;
                tracing::info!(site, "site router stopped");
                Ok(())
            }
            Command::Robot(RobotCommand::Revoke { robot_id, dir }) => {
                let pki = server::pki::PkiDir::new(&dir);
                pki.revoke(&robot_id).with_context(|| format!("revoking {robot_id}"))?;
                println!("{robot_id} revoked");
                eprintln!(
                    "a server running with {} stops admitting it within seconds (its robots reconnect)",
                    pki.server_config().display()
                );
                Ok(())
            }
            Command::Db(DbCommand::Check { db }) => {
                let db = server::db::Db::open(&db).await.context("opening the database")?;
                let result = db.integrity_check().await?;
                println!("{result}");
                if result != "ok" {
                    bail!("the database failed its integrity check");
                }
                Ok(())
            }
            Command::Db(DbCommand::Prune { db, retention, max_sample_age_s }) => {
                let retention = retention.retention();
                retention.check(std::time::Duration::from_secs(max_sample_age_s)).map_err(anyhow::Error::msg)?;
                let db = server::db::Db::open(&db).await.context("opening the database")?;
                let (path, gate, now) = (db.path().to_owned(), db.write_gate().clone(), proto::clock::now_ms());
                db.close().await;
                let pruned = tokio::task::spawn_blocking(move || {
                    server::db::retention::prune(&path, server::db::retention::Writes::Own(gate), now, &retention)
                })
                .await?
                .context("pruning")?;
                println!("{}", serde_json::to_string_pretty(&pruned)?);
                Ok(())
            }
            Command::Db(DbCommand::Backup { db, to }) => {
                let path = server::db::path_of(&db)?;
                if !path.is_file() {
                    bail!("no database at {} (from --db {db})", path.display());
                }
                let target = to.clone();
                let done = tokio::task::spawn_blocking(move || server::db::retention::backup(&path, &target))
                    .await?
                    .with_context(|| format!("backing up to {}", to.display()))?;
                println!("{}", serde_json::to_string_pretty(&done)?);
                Ok(())
            }
            Command::Bench(BenchCommand::Api(args)) => {
                if args.rows == 0 || args.robots == 0 || args.requests == 0 {
                    bail!("--rows, --robots and --requests must be positive");
                }
                let tmp = tempfile::tempdir().context("creating a temporary directory")?;
                let dir = args.dir.clone().unwrap_or_else(|| tmp.path().to_owned());
                let cfg = server::bench::ApiBench {
                    rows: args.rows,
                    robots: args.robots,
                    days: args.days as usize,
                    requests: args.requests,
                    db: args.db.clone(),
                };
                let report = server::bench::api(&cfg, &dir).await?;
                let text = serde_json::to_string_pretty(&report)?;
                println!("{text}");
                if let Some(path) = args.json {
                    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
                }
                Ok(())
            }
            Command::Bench(BenchCommand::Ingest(args)) => {
                let positive = |x: f64| x.is_finite() && x > 0.0;
                if args.robots == 0 || !positive(args.rate) || !positive(args.seconds) {
                    bail!("--robots, --rate and --seconds must be positive");
                }
                let dir = tempfile::tempdir().context("creating a temporary directory")?;
                let cfg = IngestBench {
                    robots: args.robots,
                    rate_hz: args.rate,
                    seconds: args.seconds,
                    publisher_sessions: args.sessions,
                    plain: args.plain,
                    mode: args.client.then_some(session::ZenohMode::Client),
                    server_mode: args.server_peer.then_some(session::ZenohMode::Peer),
                    secure: if args.quic { Some("quic") } else { args.tls.then_some("tls") },
                    prune_rows: args.prune_rows,
                    prune: !args.keep_history,
                    routers: args.routers,
                    // The routers run as processes of this binary, as a site's gateway runs one.
                    router_exe: Some(std::env::current_exe().context("finding this binary")?),
                    new_fleet: args.new_fleet,
                };
                let report = server::bench::run(&cfg, dir.path()).await?;
                let text = serde_json::to_string_pretty(&report)?;
                println!("{text}");
                if let Some(path) = args.json {
                    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
                }
                if report.failed() {
                    bail!(
                        "{} of {} samples lost, {} transports closed",
                        report.lost,
                        report.published,
                        report.transport_closed
                    );
                }
                Ok(())
            }
        }
    })
}
