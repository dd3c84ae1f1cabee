-- Desired state, reconciled: `expected` is the whole configuration (a wire `ConfigWire`, JSON) a
-- robot must report once the operator's change is in force; what it reports instead is drift,
-- shown and re-applied. NULL for rows written before this migration: the server then knows only
-- the last proposal, and reads no drift until the next change.
ALTER TABLE desired_config ADD COLUMN expected TEXT;

-- Who is known to have acted. A row the server writes names the operator it authenticated
-- (`source` 'server'); a row made from a robot's event names the robot the bus authenticated
-- (the access control admits a robot's identity only on its own keys) and keeps the actor the
-- robot says asked as a claim (`claimed_actor`), never as a verified actor.
ALTER TABLE config_audit ADD COLUMN source TEXT NOT NULL DEFAULT 'server';
ALTER TABLE config_audit ADD COLUMN claimed_actor TEXT;
UPDATE config_audit
SET source = 'robot',
    claimed_actor = actor,
    actor = COALESCE((SELECT name FROM robots WHERE robots.id = config_audit.robot_id), actor)
WHERE outcome = 'applied'
  AND (detail LIKE 'config_applied (event %' OR detail LIKE 'survey_started (event %');
