-- The cumulative rollups keyed by one integer: the series in the high 32 bits, the minute
-- (offset by 2^31, so any minute of +-4,000 years is positive) in the low 32. As a WITHOUT ROWID
-- table keyed by (series_id, minute), every interior page of the b-tree held whole rows, about 27
-- a page: a search of 43 M rows walked 31,000 interior pages and decoded a record at each step.
-- A rowid table's interior pages hold only keys (hundreds a page), and compare them as integers:
-- a report's searches take about half the time (BENCHMARKS.md). `series_id` and `minute` stay
-- readable as virtual columns; a search names `key` (the packing is `cumulative::key_sql` in
-- server/src/db/cumulative.rs).
CREATE TABLE rollup_cumulative_keyed (
    key                INTEGER PRIMARY KEY,
    series_id          INTEGER GENERATED ALWAYS AS (key >> 32) VIRTUAL,
    minute             INTEGER GENERATED ALWAYS AS ((key & 4294967295) - 2147483648) VIRTUAL,
    samples            INTEGER NOT NULL,
    distance_m         REAL NOT NULL,
    duration_ms        INTEGER NOT NULL,
    energy_j           REAL NOT NULL,
    energy_distance_m  REAL NOT NULL,
    throughput_sum     REAL NOT NULL,
    throughput_samples INTEGER NOT NULL,
    below_ms           INTEGER NOT NULL,
    throughput_ms      INTEGER NOT NULL,
    entropy_sum        REAL NOT NULL,
    entropy_samples    INTEGER NOT NULL,
    events_captured    REAL NOT NULL,
    events_processed   REAL NOT NULL,
    events_distance_m  REAL NOT NULL
);

INSERT INTO rollup_cumulative_keyed (key, samples, distance_m, duration_ms, energy_j, energy_distance_m,
    throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum, entropy_samples,
    events_captured, events_processed, events_distance_m)
SELECT series_id * 4294967296 + minute + 2147483648, samples, distance_m, duration_ms, energy_j,
    energy_distance_m, throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum,
    entropy_samples, events_captured, events_processed, events_distance_m
FROM rollup_cumulative ORDER BY series_id, minute;

DROP TABLE rollup_cumulative;
ALTER TABLE rollup_cumulative_keyed RENAME TO rollup_cumulative;
