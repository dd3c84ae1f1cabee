"""A mission planner's workflow through the Python client that openapi-python-client generates from
the server's own OpenAPI document (`tests/tests/planner_client.rs` generates it, as a planner would,
and runs this against a real server with robots).

Usage: planner_workflow.py BASE_URL TOKEN FROM_MS TO_MS (the report's range, passed as date-times)
Prints one JSON object of what it saw; exits non-zero (with the reason) when a step fails.
"""

import csv
import datetime
import io
import json
import sys
import time

import httpx
from fleet_energy_client import AuthenticatedClient
from fleet_energy_client.api.configuration import get_robot_config, put_robot_config
from fleet_energy_client.api.fleet import list_robots
from fleet_energy_client.api.planning import estimate_fleet_leg, estimate_leg
from fleet_energy_client.api.reports import energy_report, energy_report_csv
from fleet_energy_client.models import (
    ConfigOutcome,
    ConfigView,
    EnergyReportCsvGroupBy,
    EnergyReportGroupBy,
    ErrorBody,
    EventView,
    FleetEstimate,
    ParamsInput,
    Point,
    Report,
    RobotEstimate,
    RobotPage,
    RobotView,
    StreamRobotEvents,
    StreamRobotFailure,
    StreamRobotHeartbeat,
    StreamRobotState,
    StreamRobotTelemetry,
)
from fleet_energy_client.types import UNSET


def check(ok, what):
    if not ok:
        raise SystemExit(f"planner workflow: {what}")


def robots(client):
    """Every robot, two a page, following the cursor."""
    ids, pages, cursor = [], 0, UNSET
    while True:
        page = list_robots.sync(client=client, limit=2, cursor=cursor)
        check(isinstance(page, RobotPage), f"list_robots answered {page!r}")
        ids += [r.id for r in page.items]
        pages += 1
        check(pages <= 100, "the cursor never ends")
        if not page.next_:
            return ids, pages
        cursor = page.next_


def events_of(lines):
    """Server-Sent Events from the stream's lines: (name, data) once each event is complete."""
    name, data = None, []
    for line in lines:
        if line == "":
            if data:
                yield name or "message", "\n".join(data)
            name, data = None, []
        elif line.startswith(":"):
            continue
        else:
            field, _, value = line.partition(":")
            value = value.removeprefix(" ")
            if field == "event":
                name = value
            elif field == "data":
                data.append(value)


# Each event's generated model, and what its `data` holds (the document's `contentSchema`).
STREAM_EVENTS = {
    "telemetry": (StreamRobotTelemetry, lambda d: [Point.from_dict(p) for p in d]),
    "state": (StreamRobotState, RobotView.from_dict),
    "events": (StreamRobotEvents, lambda d: [EventView.from_dict(e) for e in d]),
    "heartbeat": (StreamRobotHeartbeat, int),
    # A tick that could not read the database says so in plain text; the stream goes on.
    "failure": (StreamRobotFailure, str),
}


def follow(client, robot, wanted, seconds):
    """A robot's live stream until each wanted event was seen (or `seconds` pass)."""
    seen = {}
    deadline = time.monotonic() + seconds
    with client.get_httpx_client().stream("GET", f"/api/v1/robots/{robot}/stream") as answer:
        check(answer.status_code == 200, f"the stream answered {answer.status_code}")
        check(answer.headers["content-type"].startswith("text/event-stream"), answer.headers["content-type"])
        for name, data in events_of(answer.iter_lines()):
            model, payload = STREAM_EVENTS[name]
            event = model.from_dict({"event": name, "data": data})
            parsed = payload(event.data) if name == "failure" else payload(json.loads(event.data))
            if name == "telemetry":
                check(all(p.t_ms > 0 for p in parsed), f"telemetry points {data}")
            if name == "state":
                check(parsed.id == robot, f"state of {parsed.id}")
            seen[name] = seen.get(name, 0) + 1
            if all(seen.get(w, 0) >= n for w, n in wanted.items()) or time.monotonic() > deadline:
                return seen
    return seen


def main():
    base, token, start, end = sys.argv[1:5]
    # A planner's times are aware date-times (a naive one has no offset, and is refused).
    start = datetime.datetime.fromtimestamp(int(start) / 1000, tz=datetime.timezone.utc)
    end = datetime.datetime.fromtimestamp(int(end) / 1000, tz=datetime.timezone.utc)
    client = AuthenticatedClient(base_url=base, token=token, raise_on_unexpected_status=True, timeout=httpx.Timeout(20.0))
    out = {}

    ids, pages = robots(client)
    out["robots"], out["pages"] = ids, pages
    robot = ids[0]

    leg = estimate_leg.sync(robot, client=client, entropy=5.73, distance_m=100.0)
    check(isinstance(leg, RobotEstimate), f"estimate_leg answered {leg!r}")
    out["estimate"] = {"robot": leg.robot, "j_per_m": leg.estimate.j_per_m, "energy_j": leg.estimate.energy_j}
    fleet = estimate_fleet_leg.sync(client=client, entropy=5.73, distance_m=100.0)
    check(isinstance(fleet, FleetEstimate), f"estimate_fleet_leg answered {fleet!r}")
    out["ranked"] = [r.robot for r in fleet.ranked]
    out["ranked_j_per_m"] = [r.estimate.j_per_m for r in fleet.ranked]

    report = energy_report.sync(client=client, from_=start, to=end, group_by=EnergyReportGroupBy.ROBOT)
    check(isinstance(report, Report), f"energy_report answered {report!r}")
    out["report"] = {
        "from_ms": report.from_ms,
        "to_ms": report.to_ms,
        "groups": {g.key: g.energy_j for g in report.groups},
        "total_energy_j": report.total.energy_j,
        "total_distance_m": report.total.distance_m,
    }
    text = energy_report_csv.sync(client=client, from_=start, to=end, group_by=EnergyReportCsvGroupBy.ROBOT)
    check(isinstance(text, str), f"energy_report_csv answered {text!r}")
    rows = list(csv.DictReader(io.StringIO(text)))
    out["csv_header"] = text.splitlines()[0]
    out["csv"] = {r["group"]: float(r["energy_j"]) for r in rows if r["section"] == "operation"}

    read = get_robot_config.sync_detailed(robot, client=client)
    check(read.status_code == 200 and isinstance(read.parsed, ConfigView), f"get_robot_config: {read.status_code}")
    etag = read.headers["etag"]
    change = put_robot_config.sync_detailed(robot, client=client, body=ParamsInput(settle_ms=600), if_match=etag)
    check(isinstance(change.parsed, ConfigOutcome), f"put_robot_config: {change.status_code} {change.content!r}")
    stale = put_robot_config.sync_detailed(robot, client=client, body=ParamsInput(settle_ms=700), if_match=etag)
    check(isinstance(stale.parsed, ErrorBody), f"a stale change answered {stale.status_code} {stale.content!r}")
    out["config"] = {
        "etag": etag,
        "version": read.parsed.version,
        "change_status": int(change.status_code),
        "change_outcome": change.parsed.outcome,
        "new_etag": change.headers["etag"],
        "stale_status": int(stale.status_code),
        "stale_detail": stale.parsed.detail,
    }

    out["stream"] = follow(client, robot, {"telemetry": 1, "state": 1, "heartbeat": 2}, 20)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
