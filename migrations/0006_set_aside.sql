-- Messages the writer could not store because of what they hold (a constraint or type failure of
-- their own, not the database's): kept here whole, with the reason, so the batch they came in is
-- stored without them and nothing is dropped unseen.
CREATE TABLE ingest_set_aside (
    id       INTEGER PRIMARY KEY,
    t_ms     INTEGER NOT NULL,
    kind     TEXT NOT NULL,
    robot    TEXT NOT NULL,
    payload  TEXT NOT NULL,
    error    TEXT NOT NULL
);
