-- What the REST API needs beyond the raw stream: configuration intent and its audit, and rollups
-- that keep reports fast on months of telemetry.

-- The configuration an operator wants for a robot, as a JSON proposal (the wire's ConfigProposal
-- fields). Kept while the robot is offline and pushed when its liveliness returns; cleared
-- (pending = 0) once the robot confirmed it.
CREATE TABLE desired_config (
    robot_id     INTEGER PRIMARY KEY REFERENCES robots(id),
    proposal     TEXT NOT NULL,
    actor        TEXT NOT NULL,
    t_ms         INTEGER NOT NULL,
    pending      INTEGER NOT NULL
);

-- Fleet defaults for robots that join (one row).
CREATE TABLE fleet_config (
    id        INTEGER PRIMARY KEY CHECK (id = 1),
    proposal  TEXT NOT NULL,
    actor     TEXT NOT NULL,
    t_ms      INTEGER NOT NULL
);

-- Every configuration change and rejection: who, when, old, new, outcome.
CREATE TABLE config_audit (
    id        INTEGER PRIMARY KEY,
    robot_id  INTEGER REFERENCES robots(id),
    t_ms      INTEGER NOT NULL,
    actor     TEXT NOT NULL,
    old       TEXT,
    new       TEXT NOT NULL,
    -- applied, rejected, invalid, pending, fleet_default
    outcome   TEXT NOT NULL,
    detail    TEXT NOT NULL
);
CREATE INDEX config_audit_robot_time ON config_audit (robot_id, t_ms);
CREATE INDEX config_audit_time ON config_audit (t_ms);

-- Per robot per minute: what reports sum. Maintained by the ingest in the same transaction as the
-- telemetry it summarises, so a report never disagrees with the rows; a day is 1,440 rows a robot
-- instead of 86,400 samples. Keyed by minute first so fleet-wide reports over a range read one
-- contiguous slice. `entropy_sum` gives the mean entropy, from which the environment is binned.
CREATE TABLE rollup_minute (
    minute          INTEGER NOT NULL,
    robot_id        INTEGER NOT NULL,
    app             TEXT NOT NULL,
    samples         INTEGER NOT NULL,
    energy_j        REAL NOT NULL,
    distance_m      REAL NOT NULL,
    throughput_sum  REAL NOT NULL,
    below_ms        INTEGER NOT NULL,
    duration_ms     INTEGER NOT NULL,
    entropy_sum     REAL NOT NULL,
    PRIMARY KEY (minute, robot_id, app)
) WITHOUT ROWID;
