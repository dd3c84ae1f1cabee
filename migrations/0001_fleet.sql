-- The fleet's store. One writer (the ingest task) and many readers (the API), so WAL mode is set
-- at connect time; this file only shapes the tables.

-- Robots by their wire id. Integer ids keep the telemetry keys small (they are repeated in every row
-- and in every index entry).
CREATE TABLE robots (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    online        INTEGER NOT NULL DEFAULT 0,
    last_seen_ms  INTEGER,
    -- The last `fleet/<robot>/info` message, verbatim JSON (grid, app, versions, configuration).
    info_json     TEXT,
    app           TEXT,
    profile       TEXT
);

-- One row per agent start: sequence numbers restart with every boot.
CREATE TABLE boots (
    id        INTEGER PRIMARY KEY,
    robot_id  INTEGER NOT NULL REFERENCES robots(id),
    boot      TEXT NOT NULL,
    first_ms  INTEGER NOT NULL,
    UNIQUE (robot_id, boot)
);

-- Telemetry. The primary key is the deduplication key (robot, boot, seq): a sample recovered from a
-- robot's cache after a restart of the server is the same row and is ignored. WITHOUT ROWID makes
-- the key the table's only B-tree; the (robot, time) index serves the API's time ranges. Inserts
-- arrive in large transactions, sorted by key, which keeps the B-tree writes local.
CREATE TABLE telemetry (
    robot_id          INTEGER NOT NULL,
    boot_id           INTEGER NOT NULL,
    seq               INTEGER NOT NULL,
    t_ms              INTEGER NOT NULL,
    period_ms         INTEGER NOT NULL,
    freq_khz          INTEGER NOT NULL,
    speed_target_mps  REAL NOT NULL,
    cpu_w             REAL NOT NULL,
    motor_w           REAL NOT NULL,
    base_w            REAL NOT NULL,
    speed_mps         REAL NOT NULL,
    throughput_mean   REAL NOT NULL,
    throughput_min    REAL NOT NULL,
    entropy_bits      REAL NOT NULL,
    event_rate        REAL NOT NULL,
    controller        TEXT NOT NULL,
    phase             TEXT NOT NULL,
    energy_j          REAL NOT NULL,
    distance_m        REAL NOT NULL,
    energy_total_j    REAL NOT NULL,
    distance_total_m  REAL NOT NULL,
    PRIMARY KEY (robot_id, boot_id, seq)
) WITHOUT ROWID;
CREATE INDEX telemetry_robot_time ON telemetry (robot_id, t_ms);

-- Every configuration a controller measured: the raw material of the energy surface.
CREATE TABLE probes (
    id            INTEGER PRIMARY KEY,
    robot_id      INTEGER NOT NULL,
    boot_id       INTEGER NOT NULL,
    seq           INTEGER NOT NULL,
    t_ms          INTEGER NOT NULL,
    app           TEXT NOT NULL,
    freq_khz      INTEGER NOT NULL,
    speed_mps     REAL NOT NULL,
    entropy_bits  REAL NOT NULL,
    j_per_m       REAL NOT NULL,
    throughput    REAL NOT NULL,
    feasible      INTEGER NOT NULL,
    accepted      INTEGER NOT NULL,
    -- Probes are recovered from the robot's cache after an outage: the same probe is one row.
    UNIQUE (robot_id, boot_id, seq)
);
CREATE INDEX probes_robot_time ON probes (robot_id, t_ms);

-- Controller and agent events (retunes, fallbacks, configuration outcomes, sensor errors).
CREATE TABLE events (
    id        INTEGER PRIMARY KEY,
    robot_id  INTEGER NOT NULL,
    boot_id   INTEGER NOT NULL,
    seq       INTEGER NOT NULL,
    t_ms      INTEGER NOT NULL,
    kind      TEXT NOT NULL,
    detail    TEXT NOT NULL,
    UNIQUE (robot_id, boot_id, seq)
);
CREATE INDEX events_robot_time ON events (robot_id, t_ms);

-- Online/offline transitions from the robots' liveliness tokens.
CREATE TABLE presence (
    id        INTEGER PRIMARY KEY,
    robot_id  INTEGER NOT NULL,
    t_ms      INTEGER NOT NULL,
    online    INTEGER NOT NULL
);
CREATE INDEX presence_robot_time ON presence (robot_id, t_ms);
