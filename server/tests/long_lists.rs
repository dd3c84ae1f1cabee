//! Lists stay whole and newest first however long they grow: a robot with 20,000 audit rows
//! (several to a millisecond) is paged through over HTTP, newest first, every row once, and its
//! configuration page shows the newest changes; events page the same way.

mod common;

use common::*;
use proto::wire::{EventKind, EventMsg, SCHEMA_VERSION};
use server::auth::Tokens;
use server::ingest::{BatchWriter, Item};
use std::collections::HashSet;
use std::sync::Arc;

const ROWS: u32 = 20_000;

/// Every page of `first` (a list path without a cursor), followed through `next`; each page's
/// items with the page count.
async fn all_pages(state: &server::http::AppState, first: &str) -> (Vec<serde_json::Value>, usize) {
    let (mut items, mut pages, mut next) = (Vec::new(), 0, None::<String>);
    loop {
        let sep = if first.contains('?') { '&' } else { '?' };
        let uri = match &next {
            Some(c) => format!("{first}{sep}cursor={c}"),
            None => first.to_owned(),
        };
        let a = call(state, "GET", &uri, None, None).await;
        assert_eq!(a.status, 200, "{uri}: {}", a.body);
        let body = a.json();
        items.extend(body["items"].as_array().unwrap_or_else(|| panic!("items in {uri}")).iter().cloned());
        pages += 1;
        assert!(pages <= ROWS as usize + 1, "{uri}: more pages than rows could fill");
        match body["next"].as_str() {
            Some(c) => next = Some(c.to_owned()),
            None => return (items, pages),
        }
    }
}

#[tokio::test]
async fn twenty_thousand_audit_rows_page_newest_first_and_the_page_shows_the_newest() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("long.db");
    let db = server::db::Db::open(&format!("sqlite://{}?mode=rwc", path.display())).await.expect("db");
    let mut writer = BatchWriter::new(&db).expect("writer");
    let info = info("r-long", "corners");
    let json = serde_json::to_string(&info).expect("json");
    writer.write(&[Item::Info(info, json)]).expect("robot known");
    let t0 = 1_780_000_000_000;
    server::db::bench::write_audit_history(&path, "r-long", ROWS, t0).expect("history");
    let state = state(&db, Arc::new(server::ingest::Stats::new(server::clock::system())), Tokens::in_memory());

    let (rows, pages) = all_pages(&state, "/api/v1/audit?robot=r-long").await;
    assert_eq!(rows.len(), ROWS as usize, "every row once over {pages} pages");
    assert_eq!(pages, (ROWS as usize).div_ceil(1000), "pages of the default size, 1000");
    let detail = |r: &serde_json::Value| r["detail"].as_str().unwrap_or_default().to_owned();
    assert_eq!(detail(&rows[0]), format!("change {}", ROWS - 1), "the newest first");
    assert_eq!(detail(&rows[rows.len() - 1]), "change 0", "the oldest last");
    let order: Vec<u32> = rows.iter().map(|r| detail(r)["change ".len()..].parse().expect("n")).collect();
    assert!(order.windows(2).all(|w| w[0] == w[1] + 1), "strictly newest first, none skipped or repeated");
    // Another page size pages the same rows.
    let (small, small_pages) = all_pages(&state, "/api/v1/audit?robot=r-long&limit=997").await;
    assert_eq!((small.len(), small_pages), (ROWS as usize, (ROWS as usize).div_ceil(997)));
    assert_eq!(small.iter().map(detail).collect::<Vec<_>>(), rows.iter().map(detail).collect::<Vec<_>>());
    // Sizes and cursors outside what a list gives are refused, naming the parameter.
    for (uri, field) in [
        ("/api/v1/audit?robot=r-long&limit=0", "limit"),
        ("/api/v1/audit?robot=r-long&limit=10001", "limit"),
        ("/api/v1/audit?robot=r-long&cursor=yesterday", "cursor"),
    ] {
        let a = call(&state, "GET", uri, None, None).await;
        assert_eq!((a.status.as_u16(), a.fields()), (422, vec![field.to_owned()]), "{uri}: {}", a.body);
    }

    // The configuration page's history: the newest changes.
    let page = call(&state, "GET", "/robots/r-long/config", None, None).await;
    assert_eq!(page.status, 200, "{}", page.body);
    assert!(page.body.contains(&format!("change {}<", ROWS - 1)), "the newest change on the page");
    assert!(!page.body.contains("change 0<"), "not the oldest");
}

#[tokio::test]
async fn events_page_newest_first_through_every_row() {
    let (db, _dir) = temp_db().await;
    let mut writer = BatchWriter::new(&db).expect("writer");
    let info = info("r-ev", "corners");
    let json = serde_json::to_string(&info).expect("json");
    let now = proto::clock::now_ms();
    let mut items = vec![Item::Info(info, json)];
    for seq in 0..2500u64 {
        items.push(Item::Event(EventMsg {
            schema: SCHEMA_VERSION,
            robot: "r-ev".into(),
            boot: "b1".into(),
            seq,
            // Two to a millisecond: a cursor must tell rows of one time apart.
            t_ms: now - 10_000 + (seq / 2) as i64,
            kind: EventKind::Converged,
            detail: format!("event {seq}"),
            change: None,
        }));
    }
    writer.write(&items).expect("written");
    let state = state(&db, Arc::new(server::ingest::Stats::new(server::clock::system())), Tokens::in_memory());
    let (rows, pages) = all_pages(&state, "/api/v1/robots/r-ev/events?limit=333").await;
    assert_eq!((rows.len(), pages), (2500, 2500usize.div_ceil(333)));
    let seen: HashSet<String> = rows.iter().map(|r| r["detail"].as_str().unwrap_or_default().to_owned()).collect();
    assert_eq!(seen.len(), 2500, "each event once");
    assert_eq!(rows[0]["detail"], "event 2499", "the newest first");
    let times: Vec<i64> = rows.iter().map(|r| r["t_ms"].as_i64().expect("t_ms")).collect();
    assert!(times.windows(2).all(|w| w[0] >= w[1]), "newest first");
}
