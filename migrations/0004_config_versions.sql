-- Configuration changes are versioned and serialised per robot. `version` is the ETag of a robot's
-- desired configuration (+1 per change the server accepts), so a client that read version N and
-- writes with `If-Match: "N"` is refused (412) when someone changed it in between.
-- `confirmed` is the whole configuration the robot last confirmed to the server (its answer to a
-- push) and `confirmed_boot` the boot that answered: it is the `old` of the audit's next change, so
-- the audit chains even while the robot's own info message is still on its way. A robot that
-- restarted (another boot) is judged by what its new info reports instead.
ALTER TABLE desired_config ADD COLUMN version INTEGER NOT NULL DEFAULT 0;
ALTER TABLE desired_config ADD COLUMN confirmed TEXT;
ALTER TABLE desired_config ADD COLUMN confirmed_boot TEXT;
