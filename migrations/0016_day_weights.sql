-- What each series' HS baseline weighs of each UTC day (its measured energy's distance, its camera
-- events and their distance), one narrow row a series and day keyed like the cumulative rollups
-- (series in the high 32 bits, the day offset by 2^31 in the low 32). A report by the fleet's days
-- read these three sums from the day rollups: 93,000 rows of six key columns and fourteen sums for
-- a month at 1,000 robots, most of its time (BENCHMARKS.md). The writer adds to it what it adds to
-- `rollup_day`, in the same transaction; a day summed again (a set-aside message taken back) is
-- summed again here from its day rollups. Never pruned, like every rollup.
CREATE TABLE rollup_day_weights (
    key                INTEGER PRIMARY KEY,
    series_id          INTEGER GENERATED ALWAYS AS (key >> 32) VIRTUAL,
    day                INTEGER GENERATED ALWAYS AS ((key & 4294967295) - 2147483648) VIRTUAL,
    energy_distance_m  REAL NOT NULL,
    events_captured    REAL NOT NULL,
    events_distance_m  REAL NOT NULL
);

INSERT INTO rollup_day_weights (key, energy_distance_m, events_captured, events_distance_m)
SELECT s.id * 4294967296 + d.day + 2147483648, d.energy_distance_m, d.events_captured, d.events_distance_m
FROM rollup_day d
JOIN rollup_series s ON s.robot_id = d.robot_id AND s.app = d.app AND s.controller = d.controller
     AND s.phase = d.phase AND s.environment = d.environment
ORDER BY 1;
