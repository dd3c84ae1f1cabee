-- Rollups keyed by what the robot was doing as well: its configured controller and the phase of
-- each period (`surveying` for an operator's survey), so an operational report leaves surveys out
-- and a report can group by controller. They also sum the work done: events captured and processed
-- (captured x throughput) over the distance of the periods that measured both, so a saving against
-- a baseline that drops events reads as what it is.
--
-- Rows summed before this migration cannot be split by phase (the rollups do not say which of their
-- rows were which); they are kept whole under controller '' and phase 'unrecorded', and their work
-- is unknown (no distance with events measured).
CREATE TABLE rollup_minute_v3 (
    minute             INTEGER NOT NULL,
    robot_id           INTEGER NOT NULL,
    app                TEXT NOT NULL,
    controller         TEXT NOT NULL,
    phase              TEXT NOT NULL,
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
    PRIMARY KEY (minute, robot_id, app, controller, phase)
) WITHOUT ROWID;
INSERT INTO rollup_minute_v3
SELECT minute, robot_id, app, '', 'unrecorded', samples, distance_m, duration_ms, energy_j, energy_distance_m,
       throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum, entropy_samples, 0, 0, 0
FROM rollup_minute;
DROP TABLE rollup_minute;
ALTER TABLE rollup_minute_v3 RENAME TO rollup_minute;

CREATE TABLE rollup_hour_v3 (
    hour               INTEGER NOT NULL,
    robot_id           INTEGER NOT NULL,
    app                TEXT NOT NULL,
    controller         TEXT NOT NULL,
    phase              TEXT NOT NULL,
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
    PRIMARY KEY (hour, robot_id, app, controller, phase)
) WITHOUT ROWID;
INSERT INTO rollup_hour_v3
SELECT hour, robot_id, app, '', 'unrecorded', samples, distance_m, duration_ms, energy_j, energy_distance_m,
       throughput_sum, throughput_samples, below_ms, throughput_ms, entropy_sum, entropy_samples, 0, 0, 0
FROM rollup_hour;
DROP TABLE rollup_hour;
ALTER TABLE rollup_hour_v3 RENAME TO rollup_hour;

-- Each robot's HS baseline is its probes at its own top frequency and speed: found by robot and
-- frequency, for every robot in one query.
CREATE INDEX probes_robot_cell ON probes (robot_id, freq_khz);
