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

UPDATE rollup_series SET
    samples = c.samples, distance_m = c.distance_m, duration_ms = c.duration_ms, energy_j = c.energy_j, energy_distance_m = c.energy_distance_m,
    throughput_sum = c.throughput_sum, throughput_samples = c.throughput_samples, below_ms = c.below_ms, throughput_ms = c.throughput_ms,
    entropy_sum = c.entropy_sum, entropy_samples = c.entropy_samples, events_captured = c.events_captured, events_processed = c.events_processed, events_distance_m = c.events_distance_m
FROM rollup_cumulative c WHERE c.series_id = rollup_series.id AND c.minute = rollup_series.last_minute;
