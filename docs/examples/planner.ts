// A mission planner's calls, typed by what `openapi-typescript` generates from the server's
// OpenAPI document (`npx openapi-typescript http://SERVER/api/v1/openapi.json -o fleet-api.d.ts`).
// CI type-checks this file against the document the server serves (`.ci/openapi-check`), so a
// change to the API that breaks a planner's code breaks the build.

import createClient from "openapi-fetch";
import type { components, operations, paths } from "./fleet-api";

type RobotPage = components["schemas"]["RobotPage"];
type RobotEstimate = components["schemas"]["RobotEstimate"];
type Report = components["schemas"]["Report"];
type ConfigView = components["schemas"]["ConfigView"];
type ConfigOutcome = components["schemas"]["ConfigOutcome"];
type ErrorBody = components["schemas"]["ErrorBody"];
type ParamsInput = components["schemas"]["ParamsInput"];
type LegQuery = operations["estimate_leg"]["parameters"]["query"];
type ReportQuery = NonNullable<operations["energy_report"]["parameters"]["query"]>;

export class FleetApi {
  constructor(
    private readonly base: string,
    private readonly token: string,
  ) {}

  private async call(path: string, init: RequestInit = {}): Promise<Response> {
    const headers = new Headers(init.headers);
    headers.set("Authorization", `Bearer ${this.token}`);
    return fetch(new URL(path, this.base), { ...init, headers });
  }

  private static query(q: Record<string, string | number | boolean | undefined>): string {
    const params = new URLSearchParams();
    for (const [k, v] of Object.entries(q)) if (v !== undefined) params.set(k, String(v));
    return params.toString();
  }

  /** Every robot's id, following the pagination cursor. */
  async robotIds(limit = 100): Promise<string[]> {
    const ids: string[] = [];
    let cursor: string | null | undefined;
    do {
      const answer = await this.call(`/api/v1/robots?${FleetApi.query({ limit, cursor: cursor ?? undefined })}`);
      const page = (await answer.json()) as RobotPage;
      ids.push(...page.items.map((r) => r.id));
      cursor = page.next;
    } while (cursor);
    return ids;
  }

  /** What a leg would cost `robot`, or why there is no estimate. */
  async estimate(robot: string, leg: LegQuery): Promise<RobotEstimate | ErrorBody> {
    const answer = await this.call(`/api/v1/robots/${encodeURIComponent(robot)}/estimate?${FleetApi.query(leg)}`);
    return (await answer.json()) as RobotEstimate | ErrorBody;
  }

  /** The energy report over a range (times as Unix ms or RFC 3339). */
  async report(q: ReportQuery): Promise<Report> {
    const answer = await this.call(`/api/v1/reports/energy?${FleetApi.query(q)}`);
    return (await answer.json()) as Report;
  }

  /** Changes a robot's configuration only if nobody changed it since it was read. */
  async change(robot: string, change: ParamsInput): Promise<ConfigOutcome | ErrorBody> {
    const path = `/api/v1/robots/${encodeURIComponent(robot)}/config`;
    const read = await this.call(path);
    if (!read.ok) return (await read.json()) as ErrorBody;
    // Never `*`: a change without the version read would land over another's.
    const version = read.headers.get("ETag");
    if (version === null) throw new Error(`no ETag on ${path}`);
    const current = (await read.json()) as ConfigView;
    console.log(`${current.robot} at version ${current.version}`);
    const answer = await this.call(path, {
      method: "PUT",
      headers: { "Content-Type": "application/json", "If-Match": version },
      body: JSON.stringify(change),
    });
    // 412: another change landed since the read; read again and decide.
    return (await answer.json()) as ConfigOutcome | ErrorBody;
  }
}

/** The same estimate through `openapi-fetch`: typed calls from the generated `paths`, none written. */
export async function estimateWithOpenapiFetch(base: string, token: string): Promise<number | string> {
  const fleet = createClient<paths>({ baseUrl: base, headers: { Authorization: `Bearer ${token}` } });
  const { data, error } = await fleet.GET("/api/v1/robots/{id}/estimate", {
    params: { path: { id: "robot-1" }, query: { entropy: 6.5, distance_m: 250 } },
  });
  return data ? data.estimate.j_per_m : (error?.detail ?? "no answer");
}
