-- Each robot's activity (app, controller, phase, environment: a series) summed from its start up
-- to the end of every minute it was active in: a report over any range of whole minutes is, per
-- series, the cumulative sums before its end less those before its start, two rows a series
-- whatever the range's length, where the minute, hour and day rollups needed a row per bucket.
-- The minute rollups stay the definition (`Rollup::add` in server/src/db/rollup.rs); a row here
-- holds the same columns summed over every minute of its series up to and including its own.
CREATE TABLE rollup_series (
    id            INTEGER PRIMARY KEY,
    robot_id      INTEGER NOT NULL,
    app           TEXT NOT NULL,
    controller    TEXT NOT NULL,
    phase         TEXT NOT NULL,
    environment   TEXT NOT NULL,
    -- The first and last minute with a cumulative row: a range outside them reads nothing.
    first_minute  INTEGER NOT NULL,
    last_minute   INTEGER NOT NULL,
    UNIQUE (robot_id, app, controller, phase, environment)
);

CREATE TABLE rollup_cumulative (
    series_id          INTEGER NOT NULL,
    minute             INTEGER NOT NULL,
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
    PRIMARY KEY (series_id, minute)
) WITHOUT ROWID;

INSERT INTO rollup_series (robot_id, app, controller, phase, environment, first_minute, last_minute)
SELECT robot_id, app, controller, phase, environment, MIN(minute), MAX(minute)
FROM rollup_minute GROUP BY robot_id, app, controller, phase, environment;

INSERT INTO rollup_cumulative
SELECT s.id, m.minute,
       SUM(m.samples) OVER w, SUM(m.distance_m) OVER w, SUM(m.duration_ms) OVER w, SUM(m.energy_j) OVER w,
       SUM(m.energy_distance_m) OVER w, SUM(m.throughput_sum) OVER w, SUM(m.throughput_samples) OVER w,
       SUM(m.below_ms) OVER w, SUM(m.throughput_ms) OVER w, SUM(m.entropy_sum) OVER w,
       SUM(m.entropy_samples) OVER w, SUM(m.events_captured) OVER w, SUM(m.events_processed) OVER w,
       SUM(m.events_distance_m) OVER w
FROM rollup_minute m
JOIN rollup_series s ON s.robot_id = m.robot_id AND s.app = m.app AND s.controller = m.controller
     AND s.phase = m.phase AND s.environment = m.environment
WINDOW w AS (PARTITION BY s.id ORDER BY m.minute ROWS UNBOUNDED PRECEDING);
