# Prometheus alerts for fleet-energy (installed by the fleet-server package at
# /usr/share/fleet-energy/prometheus/alerts.yml). Load it from prometheus.yml:
#
#   rule_files:
#     - /usr/share/fleet-energy/prometheus/alerts.yml
#
# and scrape `fleet-server serve` at /metrics (a viewer token as a bearer token, or
# --public-read). Each alert is tested, firing and not, in alerts_test.yml
# (`promtool test rules alerts_test.yml`). Per-robot series carry a `robot` label; past
# --metrics-max-robots robots reporting, they are one robot="(fleet)" series (a sum, a mean or,
# for timestamps, the stalest robot's), and these alerts then speak for the fleet.
groups:
  - name: fleet-energy-robots
    rules:
      - alert: FleetRobotOffline
        expr: time() - fleet_robot_last_seen_timestamp_seconds > 300
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "robot {{ $labels.robot }} has sent nothing for {{ $value | humanizeDuration }}"
          description: >-
            Nothing from it for more than five minutes: the robot is off, out of reach, or its
            agent stopped. A robot silent for a day leaves the series (taken as gone; the fleet
            page still lists it).

      - alert: FleetRobotInSafetyFallback
        expr: fleet_robot_fallback > 0
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "robot {{ $labels.robot }} has been in safety fallback for two minutes"
          description: >-
            The agent lost its motor or vision signal (or a sensor reads nonsense) and holds the
            safe frequency and speed. Its events on the robot page say why.

      - alert: FleetRobotLosingEvents
        expr: fleet_throughput_ratio < 0.99
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "robot {{ $labels.robot }} has processed {{ $value | humanizePercentage }} of its camera events for five minutes"
          description: >-
            The vision app drops events: the CPU frequency is too low for the speed and scene.
            The controller should have retuned; check its thresholds and the robot's surface.

      - alert: FleetConfigDriftNotResolving
        expr: fleet_config_drift_fields > 0
        for: 15m
        labels:
          severity: warning
        annotations:
          summary: "robot {{ $labels.robot }} has run {{ $value }} value(s) other than its desired configuration for 15 minutes"
          description: >-
            The server pushes the desired configuration to a drifted robot again and again; one
            that stays drifted refuses it or does not answer. Its configuration history says which.

      - alert: FleetEnergyPerMetreAboveBaseline
        # The last hour's joules per metre against the robot's own of the last week, for a robot
        # that drove at least 50 m in the hour.
        expr: |
          (
              increase(fleet_energy_joules_total[1h]) / increase(fleet_distance_metres_total[1h])
            > 1.25 * increase(fleet_energy_joules_total[7d]) / increase(fleet_distance_metres_total[7d])
          )
          and increase(fleet_distance_metres_total[1h]) > 50
        for: 30m
        labels:
          severity: info
        annotations:
          summary: "robot {{ $labels.robot }} spends {{ $value | printf \"%.1f\" }} J/m, over 1.25 times its own week"
          description: >-
            Energy per metre is a quarter above the robot's own baseline: a heavier load, a worn
            motor, a harder scene, or a controller off its optimum. Compare its report by day.

  - name: fleet-energy-server
    rules:
      - alert: FleetServerMetricsAbsent
        expr: absent(fleet_ingest_received_total)
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "no fleet-energy server has been scraped for five minutes"
          description: >-
            fleet-server is down, or Prometheus cannot reach its /metrics (the token, the
            address): nothing else here can fire meanwhile.

      - alert: FleetIngestRefusingMessages
        expr: sum by (instance, robot) (rate(fleet_ingest_rejected_messages_total[5m])) > 0
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "the ingest has refused messages of {{ $labels.robot }} for ten minutes"
          description: >-
            Malformed, implausible, mis-addressed or over-quota messages (robot="(unattributed)":
            keys that name no robot the server knows). /readyz lists the latest refusals.

      - alert: FleetIngestSettingAside
        expr: increase(fleet_ingest_set_aside_total[15m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "the ingest set {{ $value | printf \"%.0f\" }} message(s) aside in 15 minutes"
          description: >-
            Messages that could not be stored as they are were kept whole in the set-aside table;
            nothing is lost, but reports leave them out until an operator takes them back.

      - alert: FleetIngestWriterFailing
        expr: fleet_ingest_writer_failing == 1
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "the ingest's writer has failed to commit for a minute"
          description: >-
            The database refuses writes (disk full, --max-db-bytes reached, I/O error); the ingest
            retries and holds the samples, /readyz answers 503 and says why.

      - alert: FleetDatabaseDiskNearlyFull
        expr: fleet_database_disk_available_bytes / fleet_database_disk_size_bytes < 0.10
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "the database's disk has {{ $value | humanizePercentage }} left"
          description: >-
            Shorten --retain-raw, move the database to a larger disk, or add space before the
            writer fails.

      - alert: FleetDatabaseDiskFillsWithinADay
        # Only once a quarter or less is left: a nightly backup to the same disk is a steep but
        # short descent.
        expr: |
          predict_linear(fleet_database_disk_available_bytes[6h], 86400) < 0
          and fleet_database_disk_available_bytes / fleet_database_disk_size_bytes < 0.25
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: "at the last six hours' pace the database's disk is full within a day"

      - alert: FleetDatabaseNearItsLimit
        expr: fleet_database_size_bytes / (fleet_database_max_bytes > 0) > 0.90
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "the database is at {{ $value | humanizePercentage }} of --max-db-bytes"
          description: Past the limit the ingest waits and /readyz answers 503.

      - alert: FleetCertificateExpiresSoon
        # Above three days: FleetCertificateExpiresInDays takes over.
        expr: (fleet_certificate_expiry_timestamp_seconds - time() < 21 * 86400) >= 3 * 86400
        labels:
          severity: warning
        annotations:
          summary: "the server's {{ $labels.certificate }} expires in {{ $value | humanizeDuration }}"
          description: >-
            Renew it with `fleet-server pki` before it expires: robots and routers refuse an
            expired certificate and the fleet goes silent.

      - alert: FleetCertificateExpiresInDays
        expr: fleet_certificate_expiry_timestamp_seconds - time() < 3 * 86400
        labels:
          severity: critical
        annotations:
          summary: "the server's {{ $labels.certificate }} expires in {{ $value | humanizeDuration }}"
