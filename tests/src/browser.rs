//! A real browser for the dashboard tests: Debian's headless Chromium over WebDriver.
//!
//! Without Chromium a test says so and passes, unless `FLEET_REQUIRE_BROWSER=1` (set by
//! `.ci/run`), where a missing browser fails it. Screenshots go to `target/screenshots/`.

use crate::fleet::{eventually, port, within};
use crate::repo_root;
use fantoccini::{Client, ClientBuilder, Locator};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(40);
const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// The chromedriver process, killed with its session.
#[derive(Debug)]
pub struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A headless Chromium session (light or `dark` scheme) with its own profile at `profile`; `None`
/// (the test passes, saying so) when Chromium is not installed, unless `FLEET_REQUIRE_BROWSER=1`.
pub async fn browser(profile: &std::path::Path, dark: bool) -> Option<(Driver, Client)> {
    let present = std::path::Path::new(CHROMIUM).exists() && std::path::Path::new(CHROMEDRIVER).exists();
    if !present {
        assert!(
            std::env::var("FLEET_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "FLEET_REQUIRE_BROWSER=1 but {CHROMIUM} or {CHROMEDRIVER} is missing (apt-get install chromium chromium-driver)"
        );
        eprintln!("skipped: {CHROMIUM} or {CHROMEDRIVER} not installed");
        return None;
    }
    let port = port();
    let child = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver starts");
    let driver = Driver(child);
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed() < T, "chromedriver did not listen within {T:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut caps = serde_json::Map::new();
    let mut args = vec![
        "--headless".to_owned(),
        "--no-sandbox".into(),
        "--disable-gpu".into(),
        "--disable-dev-shm-usage".into(),
        "--disable-quic".into(),
        "--no-first-run".into(),
        "--disable-background-networking".into(),
        "--disable-component-update".into(),
        "--disable-sync".into(),
        "--hide-scrollbars".into(),
        "--window-size=1400,1000".into(),
        format!("--user-data-dir={}", profile.display()),
    ];
    // The operating system's dark scheme, so `prefers-color-scheme: dark` matches.
    if dark {
        args.push("--force-dark-mode".into());
    }
    caps.insert("goog:chromeOptions".into(), serde_json::json!({ "binary": CHROMIUM, "args": args }));
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let client = within(
        T,
        "a browser session",
        ClientBuilder::new(connector).capabilities(caps).connect(&format!("http://127.0.0.1:{port}")),
    )
    .await
    .expect("webdriver session");
    Some((driver, client))
}

/// The window as `target/screenshots/<name>.png`.
pub async fn screenshot(c: &Client, name: &str) {
    let dir = std::env::var("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| repo_root().join("target"))
        .join("screenshots");
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    let png = c.screenshot().await.expect("screenshot");
    std::fs::write(dir.join(format!("{name}.png")), png).expect("write screenshot");
}

/// Fails when the page's script collected an error.
pub async fn no_page_errors(c: &Client, page: &str) {
    let errors = c.execute("return window.__errors || ['no error collector']", vec![]).await.expect("script");
    assert_eq!(errors, serde_json::json!([]), "errors in the browser console on {page}");
}

/// The text of the first element matching `css` (empty when none).
pub async fn text(c: &Client, css: &str) -> String {
    match c.find(Locator::Css(css)).await {
        Ok(e) => e.text().await.unwrap_or_default(),
        Err(_) => String::new(),
    }
}

/// Signs in with `token` through the login page.
pub async fn sign_in(c: &Client, base: &str, token: &str) {
    c.goto(&format!("{base}/logout")).await.expect("logout");
    c.goto(&format!("{base}/login")).await.expect("login page");
    c.find(Locator::Id("token")).await.expect("token field").send_keys(token).await.expect("type");
    c.find(Locator::Css("button[type=submit]")).await.expect("button").click().await.expect("click");
    eventually(T, "the fleet page after login", || async {
        match c.find(Locator::Id("fleet")).await {
            Ok(_) => Ok(()),
            Err(e) => Err(e.to_string()),
        }
    })
    .await;
}
