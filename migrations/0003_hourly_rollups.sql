-- Hourly rollups beside the per-minute ones: a day's report reads 24 rows a robot instead of 1,440
-- (the minute rows only fill the partial hours at the edges of the range). Same columns, same
-- meaning; maintained by the ingest in the same transaction as the minute rows.
CREATE TABLE rollup_hour (
    hour            INTEGER NOT NULL,
    robot_id        INTEGER NOT NULL,
    app             TEXT NOT NULL,
    samples         INTEGER NOT NULL,
    energy_j        REAL NOT NULL,
    distance_m      REAL NOT NULL,
    throughput_sum  REAL NOT NULL,
    below_ms        INTEGER NOT NULL,
    duration_ms     INTEGER NOT NULL,
    entropy_sum     REAL NOT NULL,
    PRIMARY KEY (hour, robot_id, app)
) WITHOUT ROWID;

INSERT INTO rollup_hour
SELECT minute / 60, robot_id, app, SUM(samples), SUM(energy_j), SUM(distance_m), SUM(throughput_sum),
       SUM(below_ms), SUM(duration_ms), SUM(entropy_sum)
FROM rollup_minute GROUP BY minute / 60, robot_id, app;
