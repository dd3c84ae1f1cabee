//! When a watched file is looked at again: every [`RELOAD_EVERY`], or at once on SIGHUP (which
//! also says to take the file even if it looks the same). The tokens file, the server's Zenoh
//! file and a site router's file are watched this way.

/// How often a watched file is looked at.
pub const RELOAD_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The next look at a watched file.
#[derive(Debug)]
pub struct Looks {
    tick: tokio::time::Interval,
    hangup: Option<tokio::signal::unix::Signal>,
}

impl Looks {
    /// Looks every [`RELOAD_EVERY`] and on SIGHUP (if the signal cannot be listened to, only the
    /// former).
    pub fn new() -> Looks {
        Looks {
            tick: tokio::time::interval(RELOAD_EVERY),
            hangup: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()).ok(),
        }
    }

    /// Waits for the next look: `true` when a SIGHUP asked for it (take the file even if it
    /// looks the same).
    pub async fn next(&mut self) -> bool {
        tokio::select! {
            _ = self.tick.tick() => false,
            _ = async {
                match self.hangup.as_mut() {
                    Some(h) => { h.recv().await; }
                    None => std::future::pending::<()>().await,
                }
            } => true,
        }
    }
}

impl Default for Looks {
    fn default() -> Self {
        Looks::new()
    }
}
