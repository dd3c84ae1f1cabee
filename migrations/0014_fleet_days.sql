-- Each UTC day's sums over the whole fleet, per activity (app, controller, phase, environment):
-- a report by day reads a row a day and activity here instead of a row a robot, and only the
-- three sums each robot's own HS baseline weighs (its measured distance, its events and their
-- distance) from the day rollups. The writer adds to it what it adds to `rollup_day`, in the same
-- transaction; a day the ingest sums again (a set-aside message taken back) is summed again here
-- from its day rollups. Never pruned, like every rollup.
CREATE TABLE rollup_fleet_day (
    day                INTEGER NOT NULL,
    app                TEXT NOT NULL,
    controller         TEXT NOT NULL,
    phase              TEXT NOT NULL,
    environment        TEXT NOT NULL,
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
    events_distance_m  REAL NOT NULL,
    PRIMARY KEY (day, app, controller, phase, environment)
) WITHOUT ROWID;
INSERT INTO rollup_fleet_day
SELECT day, app, controller, phase, environment, SUM(samples), SUM(distance_m), SUM(duration_ms), SUM(energy_j), SUM(energy_distance_m), SUM(throughput_sum), SUM(throughput_samples), SUM(below_ms), SUM(throughput_ms), SUM(entropy_sum), SUM(entropy_samples), SUM(events_captured), SUM(events_processed), SUM(events_distance_m)
FROM rollup_day GROUP BY day, app, controller, phase, environment;
