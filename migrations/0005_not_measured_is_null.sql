-- Wire schema 2: a reading a robot did not measure arrives as null and is stored as NULL, never as
-- 0 (a throughput dropout read as 0 counted the period as losing events; a power dropout as 0 W;
-- an entropy dropout as 0 bits moved the environment bin). SQLite cannot drop NOT NULL in place,
-- so the table is rebuilt with the same key and index.
CREATE TABLE telemetry_v2 (
    robot_id          INTEGER NOT NULL,
    boot_id           INTEGER NOT NULL,
    seq               INTEGER NOT NULL,
    t_ms              INTEGER NOT NULL,
    period_ms         INTEGER NOT NULL,
    freq_khz          INTEGER NOT NULL,
    speed_target_mps  REAL NOT NULL,
    cpu_w             REAL,
    motor_w           REAL,
    base_w            REAL,
    speed_mps         REAL,
    throughput_mean   REAL,
    throughput_min    REAL,
    entropy_bits      REAL,
    event_rate        REAL,
    controller        TEXT NOT NULL,
    phase             TEXT NOT NULL,
    -- NULL unless CPU and motor power were measured on every tick of the period.
    energy_j          REAL,
    distance_m        REAL NOT NULL,
    energy_total_j    REAL NOT NULL,
    distance_total_m  REAL NOT NULL,
    PRIMARY KEY (robot_id, boot_id, seq)
) WITHOUT ROWID;
INSERT INTO telemetry_v2 SELECT * FROM telemetry;
DROP TABLE telemetry;
ALTER TABLE telemetry_v2 RENAME TO telemetry;
CREATE INDEX telemetry_robot_time ON telemetry (robot_id, t_ms);

-- Rollups count what was measured beside what was summed, so a mean or a ratio divides by the
-- samples that had the reading: J/m is energy over the distance of the periods whose energy is
-- known, mean throughput is over the samples that measured it, time below the minimum is out of
-- the time that measured it, and the environment bin is the mean of the measured entropies
-- (none measured: the environment is unknown). Existing rows measured everything.
ALTER TABLE rollup_minute ADD COLUMN energy_distance_m REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_minute ADD COLUMN throughput_samples INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_minute ADD COLUMN throughput_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_minute ADD COLUMN entropy_samples INTEGER NOT NULL DEFAULT 0;
UPDATE rollup_minute SET energy_distance_m = distance_m, throughput_samples = samples, throughput_ms = duration_ms,
    entropy_samples = samples;
ALTER TABLE rollup_hour ADD COLUMN energy_distance_m REAL NOT NULL DEFAULT 0;
ALTER TABLE rollup_hour ADD COLUMN throughput_samples INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_hour ADD COLUMN throughput_ms INTEGER NOT NULL DEFAULT 0;
ALTER TABLE rollup_hour ADD COLUMN entropy_samples INTEGER NOT NULL DEFAULT 0;
UPDATE rollup_hour SET energy_distance_m = distance_m, throughput_samples = samples, throughput_ms = duration_ms,
    entropy_samples = samples;
