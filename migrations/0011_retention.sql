-- Retention: raw rows older than what the fleet keeps are deleted (the rollups and the audit are
-- kept for ever). `before_ms` is the horizon of each family: its rows older than it may be gone,
-- so the writer refuses any that arrive (a replayed sample could otherwise be summed twice) and a
-- telemetry series before it is read from the rollups. It only moves forward.
CREATE TABLE pruned (
    what       TEXT PRIMARY KEY CHECK (what IN ('telemetry', 'events')),
    before_ms  INTEGER NOT NULL
) WITHOUT ROWID;

-- The set-aside table is pruned with the events, by time.
CREATE INDEX ingest_set_aside_time ON ingest_set_aside (t_ms);

-- The probes each robot measured, summed per cell and environment, kept for ever: a report's HS
-- baseline (the probes at a robot's top frequency and speed) reads these, so pruning the probes
-- does not change a report. The environment is the probe's entropy bin (bounds as
-- `ENV_BOUNDS` in server/src/db/queries.rs: 6.135 and 6.965 bits). A probe that did not measure
-- its entropy, J/m or throughput says nothing of a cell's cost and is not summed.
CREATE TABLE probe_cells (
    robot_id        INTEGER NOT NULL,
    app             TEXT NOT NULL,
    freq_khz        INTEGER NOT NULL,
    speed_mps       REAL NOT NULL,
    environment     TEXT NOT NULL,
    probes          INTEGER NOT NULL,
    j_per_m_sum     REAL NOT NULL,
    throughput_sum  REAL NOT NULL,
    PRIMARY KEY (robot_id, app, freq_khz, speed_mps, environment)
) WITHOUT ROWID;
INSERT INTO probe_cells
SELECT robot_id, app, freq_khz, speed_mps,
       CASE WHEN entropy_bits < 6.135 THEN 'low' WHEN entropy_bits < 6.965 THEN 'medium' ELSE 'high' END,
       COUNT(*), SUM(j_per_m), SUM(throughput)
FROM probes WHERE entropy_bits IS NOT NULL AND j_per_m IS NOT NULL AND throughput IS NOT NULL
GROUP BY 1, 2, 3, 4, 5;

-- The rollups are keyed by environment too: each period's own entropy bin (the bounds of
-- `ENV_BOUNDS`, as above; `unknown` when it measured none), so every tier is a plain sum of its
-- rows and a report's environments mean the same whatever the tiers it reads. Rows summed before
-- this keep the bin of their bucket's mean entropy, which is what the reports showed for them.
CREATE TABLE rollup_minute_v4 (
    minute             INTEGER NOT NULL,
    robot_id           INTEGER NOT NULL,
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
    PRIMARY KEY (minute, robot_id, app, controller, phase, environment)
) WITHOUT ROWID;
INSERT INTO rollup_minute_v4
SELECT minute, robot_id, app, controller, phase,
       CASE WHEN scene_n = 0 THEN 'unknown' WHEN scene_sum / scene_n < 6.135 THEN 'low' WHEN scene_sum / scene_n < 6.965 THEN 'medium' ELSE 'high' END,
       samples, distance_m, duration_ms, energy_j, energy_distance_m, throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum, entropy_samples, events_captured, events_processed, events_distance_m
FROM (SELECT *, SUM(entropy_sum) OVER w AS scene_sum, SUM(entropy_samples) OVER w AS scene_n FROM rollup_minute
      WINDOW w AS (PARTITION BY minute, robot_id, app));
DROP TABLE rollup_minute;
ALTER TABLE rollup_minute_v4 RENAME TO rollup_minute;

CREATE TABLE rollup_hour_v4 (
    hour               INTEGER NOT NULL,
    robot_id           INTEGER NOT NULL,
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
    PRIMARY KEY (hour, robot_id, app, controller, phase, environment)
) WITHOUT ROWID;
INSERT INTO rollup_hour_v4
SELECT hour, robot_id, app, controller, phase,
       CASE WHEN scene_n = 0 THEN 'unknown' WHEN scene_sum / scene_n < 6.135 THEN 'low' WHEN scene_sum / scene_n < 6.965 THEN 'medium' ELSE 'high' END,
       samples, distance_m, duration_ms, energy_j, energy_distance_m, throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum, entropy_samples, events_captured, events_processed, events_distance_m
FROM (SELECT *, SUM(entropy_sum) OVER w AS scene_sum, SUM(entropy_samples) OVER w AS scene_n FROM rollup_hour
      WINDOW w AS (PARTITION BY hour, robot_id, app));
DROP TABLE rollup_hour;
ALTER TABLE rollup_hour_v4 RENAME TO rollup_hour;

-- Day rollups beside the hour and minute ones (same columns, same meaning; a day is the sum of
-- its hours), maintained by the ingest in the same transaction: a month's report reads a row a
-- day, and the fleet overview's "today" one row a robot.
CREATE TABLE rollup_day (
    day                INTEGER NOT NULL,
    robot_id           INTEGER NOT NULL,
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
    PRIMARY KEY (day, robot_id, app, controller, phase, environment)
) WITHOUT ROWID;
INSERT INTO rollup_day
SELECT hour / 24, robot_id, app, controller, phase, environment, SUM(samples), SUM(distance_m), SUM(duration_ms), SUM(energy_j), SUM(energy_distance_m), SUM(throughput_sum), SUM(throughput_samples), SUM(below_ms), SUM(throughput_ms), SUM(entropy_sum), SUM(entropy_samples), SUM(events_captured), SUM(events_processed), SUM(events_distance_m)
FROM rollup_hour GROUP BY hour / 24, robot_id, app, controller, phase, environment;
