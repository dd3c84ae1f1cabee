-- A probe's entropy, J/m and throughput are NULL when the robot did not measure them, as telemetry's
-- readings are since 0005: an entropy dropout stored as 0 bits put the probe in a scene of its own
-- (and the "low" environment of the HS baselines); a J/m that was not finite stored as 0 made the
-- cell look free. SQLite cannot drop NOT NULL in place, so the table is rebuilt with the same key,
-- ids (the lists' cursors) and indexes. Rows stored before this migration keep their values: a 0
-- written by an older agent cannot be told from a measured 0.
CREATE TABLE probes_v2 (
    id            INTEGER PRIMARY KEY,
    robot_id      INTEGER NOT NULL,
    boot_id       INTEGER NOT NULL,
    seq           INTEGER NOT NULL,
    t_ms          INTEGER NOT NULL,
    app           TEXT NOT NULL,
    freq_khz      INTEGER NOT NULL,
    speed_mps     REAL NOT NULL,
    entropy_bits  REAL,
    j_per_m       REAL,
    throughput    REAL,
    feasible      INTEGER NOT NULL,
    accepted      INTEGER NOT NULL,
    UNIQUE (robot_id, boot_id, seq)
);
INSERT INTO probes_v2 (id, robot_id, boot_id, seq, t_ms, app, freq_khz, speed_mps, entropy_bits, j_per_m, throughput,
    feasible, accepted)
    SELECT id, robot_id, boot_id, seq, t_ms, app, freq_khz, speed_mps, entropy_bits, j_per_m, throughput, feasible,
    accepted FROM probes;
DROP TABLE probes;
ALTER TABLE probes_v2 RENAME TO probes;
CREATE INDEX probes_robot_time ON probes (robot_id, t_ms);
CREATE INDEX probes_robot_cell ON probes (robot_id, freq_khz);
