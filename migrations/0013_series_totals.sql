-- Each series' newest sums (its last cumulative row, the sums over its whole history) kept beside
-- its key: a report over a range that ends after a series' last minute (every report up to now)
-- reads them with the series instead of searching the series' last row, so it searches one side
-- of each series, not two. The writer adds to them what it adds to the last row, so they equal
-- it to the last bit (server/src/db/cumulative.rs; the ingest's property tests check it).
ALTER TABLE rollup_series ADD COLUMN samples INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN distance_m REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN duration_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN energy_j REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN energy_distance_m REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN throughput_sum REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN throughput_samples INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN below_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN throughput_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN entropy_sum REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN entropy_samples INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN events_captured REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN events_processed REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_series ADD COLUMN events_distance_m REAL NOT NULL DEFAULT 0;

-- A subquery per series (one search of the primary key each): the same statement as a join
-- (`UPDATE ... FROM`) scanned every cumulative row, a minute at 1,000 robots x 30 days.
UPDATE rollup_series SET
    (samples, distance_m, duration_ms, energy_j, energy_distance_m, throughput_sum, throughput_samples, below_ms,
     throughput_ms, entropy_sum, entropy_samples, events_captured, events_processed, events_distance_m) =
    (SELECT samples, distance_m, duration_ms, energy_j, energy_distance_m, throughput_sum, throughput_samples,
            below_ms, throughput_ms, entropy_sum, entropy_samples, events_captured, events_processed,
            events_distance_m
     FROM rollup_cumulative c WHERE c.series_id = rollup_series.id AND c.minute = rollup_series.last_minute)
WHERE EXISTS (SELECT 1 FROM rollup_cumulative c WHERE c.series_id = rollup_series.id AND c.minute = rollup_series.last_minute);
