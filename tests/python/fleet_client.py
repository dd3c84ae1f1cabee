"""A Python eclipse-zenoh client of a TLS fleet, as the README shows it: it joins with a robot's
enrolled file, publishes six samples as that robot (stored), tries to publish as another robot and
to query another robot's configuration (both refused by the server's access control), and
prints what it saw as one JSON line.

Usage: fleet_client.py ENROLLED_FILE ROBOT_ID OTHER_ROBOT_ID
"""

import json
import sys
import time

import zenoh


def telemetry(robot, seq):
    return {
        "schema": 2, "robot": robot, "boot": "python", "seq": seq, "t_ms": int(time.time() * 1000),
        "period_ms": 1000, "freq_khz": 960000, "speed_target_mps": 0.3, "cpu_w": 1.0, "motor_w": 1.0,
        "base_w": 0.5, "speed_mps": 0.3, "throughput_mean": 1.0, "throughput_min": 1.0,
        "entropy_bits": 6.0, "event_rate": 10000.0, "controller": "frontier", "phase": "converged",
        "energy_j": 0.1, "distance_m": 0.3, "energy_total_j": 0.1 * (seq + 1),
        "distance_total_m": 0.3 * (seq + 1),
    }


def main():
    enrolled, me, other = sys.argv[1:4]
    session = zenoh.open(zenoh.Config.from_file(enrolled))
    for seq in range(5):
        session.put(f"fleet/{me}/telemetry", json.dumps(telemetry(me, seq)))
        session.put(f"fleet/{other}/telemetry", json.dumps(telemetry(other, seq)))
    # One more of its own after the forged ones: once it is stored, they had their chance.
    session.put(f"fleet/{me}/telemetry", json.dumps(telemetry(me, 5)))
    answers = 0
    for reply in session.get(f"fleet/{other}/config", payload=json.dumps(
            {"schema": 1, "actor": "python", "controller": "paper"}), timeout=3.0):
        if reply.ok is not None:
            answers += 1
    session.close()
    print(json.dumps({"published_as": me, "forged_as": other, "config_answers": answers}))


if __name__ == "__main__":
    main()
