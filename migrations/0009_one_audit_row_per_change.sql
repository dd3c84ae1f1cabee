-- One audit row per change. Until now a change the server pushed was recorded twice: `applied`
-- by the server when the robot replied, and `applied_on_robot` from the robot's own event. The
-- robot's event is now the one `applied` row; the server's copies of changes that the robot
-- also reported (same robot, same configuration, within a minute) go, and the robot's rows take
-- the one name.
DELETE FROM config_audit
WHERE outcome = 'applied'
  AND EXISTS (
    SELECT 1 FROM config_audit AS e
    WHERE e.outcome = 'applied_on_robot'
      AND e.robot_id = config_audit.robot_id
      AND e.new = config_audit.new
      AND e.t_ms BETWEEN config_audit.t_ms - 60000 AND config_audit.t_ms + 60000
  );
UPDATE config_audit SET outcome = 'applied' WHERE outcome = 'applied_on_robot';
