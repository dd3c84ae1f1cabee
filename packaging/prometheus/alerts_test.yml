# Unit tests of alerts.yml: each alert just before it must fire (none), at the first evaluation
# it must (fired), and beside series just the other side of its threshold (never fired):
# `promtool test rules alerts_test.yml` (Debian's prometheus package; .ci/packages runs it).
# Series are synthetic; a unit test's clock starts at Unix time 0, so a timestamp near 0 is "now".
rule_files:
  - alerts.yml
evaluation_interval: 1m
tests:
  - name: robots
    interval: 1m
    input_series:
      # silent was last heard at time 0; live always in the last minute.
      - series: 'fleet_robot_last_seen_timestamp_seconds{robot="silent"}'
        values: '0x20'
      - series: 'fleet_robot_last_seen_timestamp_seconds{robot="live"}'
        values: '0+60x20'
      # stuck holds fallback from minute 2; flapping never for two minutes in a row.
      - series: 'fleet_robot_fallback{robot="stuck"}'
        values: '0 0 1 1 1 1 1 1 1 1'
      # A fleet too large for per-robot series: the share of robots in fallback.
      - series: 'fleet_robot_fallback{robot="(fleet)"}'
        values: '0 0 0.2 0.2 0.2 0.2 0.2 0.2 0.2 0.2'
      - series: 'fleet_robot_fallback{robot="flapping"}'
        values: '1 0 1 0 1 0 1 0 1 0'
      - series: 'fleet_throughput_ratio{robot="lossy"}'
        values: '0.5x10'
      - series: 'fleet_throughput_ratio{robot="marginal"}'
        values: '0.985x10'
      - series: 'fleet_throughput_ratio{robot="fine"}'
        values: '1x10'
      - series: 'fleet_throughput_ratio{robot="dips"}'
        values: '0.98 1 0.98 1 0.98 1 0.98 1 0.98 1 0.98'
      - series: 'fleet_config_drift_fields{robot="drifted"}'
        values: '2x20'
      - series: 'fleet_config_drift_fields{robot="in-force"}'
        values: '0x20'
    alert_rule_test:
      - eval_time: 6m
        alertname: FleetRobotOffline
        exp_alerts: []
      - eval_time: 7m
        alertname: FleetRobotOffline
        exp_alerts:
          - exp_labels: {severity: warning, robot: silent}
            exp_annotations:
              summary: "robot silent has sent nothing for 7m 0s"
              description: "Nothing from it for more than five minutes: the robot is off, out of reach, or its agent stopped. A robot silent for a day leaves the series (taken as gone; the fleet page still lists it)."
      - eval_time: 3m
        alertname: FleetRobotInSafetyFallback
        exp_alerts: []
      - eval_time: 4m
        alertname: FleetRobotInSafetyFallback
        exp_alerts:
          - exp_labels: {severity: warning, robot: "(fleet)"}
            exp_annotations:
              summary: "robot (fleet) has been in safety fallback for two minutes"
              description: "The agent lost its motor or vision signal (or a sensor reads nonsense) and holds the safe frequency and speed. Its events on the robot page say why."
          - exp_labels: {severity: warning, robot: stuck}
            exp_annotations:
              summary: "robot stuck has been in safety fallback for two minutes"
              description: "The agent lost its motor or vision signal (or a sensor reads nonsense) and holds the safe frequency and speed. Its events on the robot page say why."
      - eval_time: 4m
        alertname: FleetRobotLosingEvents
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetRobotLosingEvents
        exp_alerts:
          - exp_labels: {severity: warning, robot: lossy}
            exp_annotations:
              summary: "robot lossy has processed 50% of its camera events for five minutes"
              description: "The vision app drops events: the CPU frequency is too low for the speed and scene. The controller should have retuned; check its thresholds and the robot's surface."
          - exp_labels: {severity: warning, robot: marginal}
            exp_annotations:
              summary: "robot marginal has processed 98.5% of its camera events for five minutes"
              description: "The vision app drops events: the CPU frequency is too low for the speed and scene. The controller should have retuned; check its thresholds and the robot's surface."
      - eval_time: 14m
        alertname: FleetConfigDriftNotResolving
        exp_alerts: []
      - eval_time: 15m
        alertname: FleetConfigDriftNotResolving
        exp_alerts:
          - exp_labels: {severity: warning, robot: drifted}
            exp_annotations:
              summary: "robot drifted has run 2 value(s) other than its desired configuration for 15 minutes"
              description: "The server pushes the desired configuration to a drifted robot again and again; one that stays drifted refuses it or does not answer. Its configuration history says which."

  - name: energy per metre against the robot's own week
    # Every 15 minutes a robot drives 25 m. For a week each spent 10 J/m; then, for 25 hours,
    # heavy 20 J/m, mild 12 (under 1.25 times its week), steady still 10; parked spent like
    # heavy but stopped, crawling like heavy at 10 m an hour (under the 50 m the alert needs).
    interval: 15m
    input_series:
      - series: 'fleet_distance_metres_total{robot="heavy"}'
        values: '0+25x800'
      - series: 'fleet_energy_joules_total{robot="heavy"}'
        values: '0+250x700 175500+500x99'
      - series: 'fleet_distance_metres_total{robot="mild"}'
        values: '0+25x800'
      - series: 'fleet_energy_joules_total{robot="mild"}'
        values: '0+250x700 175300+300x99'
      - series: 'fleet_distance_metres_total{robot="steady"}'
        values: '0+25x800'
      - series: 'fleet_energy_joules_total{robot="steady"}'
        values: '0+250x800'
      - series: 'fleet_distance_metres_total{robot="parked"}'
        values: '0+25x700 17500x99'
      - series: 'fleet_energy_joules_total{robot="parked"}'
        values: '0+250x700 175500+500x99'
      - series: 'fleet_distance_metres_total{robot="crawling"}'
        values: '0+25x700 17502.5+2.5x99'
      - series: 'fleet_energy_joules_total{robot="crawling"}'
        values: '0+250x700 175500+500x99'
    alert_rule_test:
      - eval_time: 170h
        alertname: FleetEnergyPerMetreAboveBaseline
        exp_alerts: []
      - eval_time: 200h
        alertname: FleetEnergyPerMetreAboveBaseline
        exp_alerts:
          - exp_labels: {severity: info, robot: heavy}
            exp_annotations:
              summary: "robot heavy spends 20.0 J/m, over 1.25 times its own week"
              description: "Energy per metre is a quarter above the robot's own baseline: a heavier load, a worn motor, a harder scene, or a controller off its optimum. Compare its report by day."

  - name: no server scraped
    interval: 1m
    input_series:
      - series: 'up{job="something-else"}'
        values: '1x10'
    alert_rule_test:
      - eval_time: 4m
        alertname: FleetServerMetricsAbsent
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetServerMetricsAbsent
        exp_alerts:
          - exp_labels: {severity: critical}
            exp_annotations:
              summary: "no fleet-energy server has been scraped for five minutes"
              description: "fleet-server is down, or Prometheus cannot reach its /metrics (the token, the address): nothing else here can fire meanwhile."

  - name: server
    interval: 1m
    input_series:
      - series: 'fleet_ingest_received_total'
        values: '0+100x40'
      - series: 'fleet_ingest_rejected_messages_total{robot="(unattributed)"}'
        values: '0+10x30'
      - series: 'fleet_ingest_rejected_messages_total{robot="quiet"}'
        values: '5x30'
      # One message set aside at minute 5, none after.
      - series: 'fleet_ingest_set_aside_total'
        values: '0x4 1x25'
      - series: 'fleet_ingest_writer_failing{instance="failing"}'
        values: '0 0 1 1 1 1 1 1'
      - series: 'fleet_ingest_writer_failing{instance="recovering"}'
        values: '1 0 1 0 1 0 1 0'
      # Free space: 5 %, 9 %, exactly 10 % and half.
      - series: 'fleet_database_disk_available_bytes{instance="full"}'
        values: '5x40'
      - series: 'fleet_database_disk_size_bytes{instance="full"}'
        values: '100x40'
      - series: 'fleet_database_disk_available_bytes{instance="edge"}'
        values: '9x40'
      - series: 'fleet_database_disk_size_bytes{instance="edge"}'
        values: '100x40'
      - series: 'fleet_database_disk_available_bytes{instance="tenth"}'
        values: '10x40'
      - series: 'fleet_database_disk_size_bytes{instance="tenth"}'
        values: '100x40'
      - series: 'fleet_database_disk_available_bytes{instance="roomy"}'
        values: '50x40'
      - series: 'fleet_database_disk_size_bytes{instance="roomy"}'
        values: '100x40'
      # Filling: a fifth left, full in under a day at its pace; week: under a quarter left,
      # full in about three days; backup: as steep as filling, but four fifths left.
      - series: 'fleet_database_disk_available_bytes{instance="filling"}'
        values: '1000000000-1000000x120'
      - series: 'fleet_database_disk_size_bytes{instance="filling"}'
        values: '5000000000x120'
      - series: 'fleet_database_disk_available_bytes{instance="week"}'
        values: '1000000000-200000x120'
      - series: 'fleet_database_disk_size_bytes{instance="week"}'
        values: '4500000000x120'
      - series: 'fleet_database_disk_available_bytes{instance="backup"}'
        values: '4000000000-3000000x120'
      - series: 'fleet_database_disk_size_bytes{instance="backup"}'
        values: '5000000000x120'
      - series: 'fleet_database_size_bytes{instance="at-limit"}'
        values: '95x10'
      - series: 'fleet_database_max_bytes{instance="at-limit"}'
        values: '100x10'
      - series: 'fleet_database_size_bytes{instance="edge"}'
        values: '92x10'
      - series: 'fleet_database_max_bytes{instance="edge"}'
        values: '100x10'
      - series: 'fleet_database_size_bytes{instance="below"}'
        values: '50x10'
      - series: 'fleet_database_max_bytes{instance="below"}'
        values: '100x10'
      - series: 'fleet_database_size_bytes{instance="no-limit"}'
        values: '50x10'
      - series: 'fleet_database_max_bytes{instance="no-limit"}'
        values: '0x10'
      # Expiring in 11.6 days, 15 days, 2.5 days, 1.2 days and 100 days (the clock starts at 0).
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="listen_certificate"}'
        values: '1000000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="fortnight"}'
        values: '1296000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="near"}'
        values: '216000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="old"}'
        values: '100000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="new"}'
        values: '8640000x10'
    alert_rule_test:
      - eval_time: 10m
        alertname: FleetServerMetricsAbsent
        exp_alerts: []
      - eval_time: 10m
        alertname: FleetIngestRefusingMessages
        exp_alerts: []
      - eval_time: 11m
        alertname: FleetIngestRefusingMessages
        exp_alerts:
          - exp_labels: {severity: warning, robot: "(unattributed)"}
            exp_annotations:
              summary: "the ingest has refused messages of (unattributed) for ten minutes"
              description: "Malformed, implausible, mis-addressed or over-quota messages (robot=\"(unattributed)\": keys that name no robot the server knows). /readyz lists the latest refusals."
      - eval_time: 4m
        alertname: FleetIngestSettingAside
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetIngestSettingAside
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations:
              summary: "the ingest set 1 message(s) aside in 15 minutes"
              description: "Messages that could not be stored as they are were kept whole in the set-aside table; nothing is lost, but reports leave them out until an operator takes them back."
      - eval_time: 19m
        alertname: FleetIngestSettingAside
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations:
              summary: "the ingest set 1 message(s) aside in 15 minutes"
              description: "Messages that could not be stored as they are were kept whole in the set-aside table; nothing is lost, but reports leave them out until an operator takes them back."
      - eval_time: 21m
        alertname: FleetIngestSettingAside
        exp_alerts: []
      - eval_time: 2m
        alertname: FleetIngestWriterFailing
        exp_alerts: []
      - eval_time: 3m
        alertname: FleetIngestWriterFailing
        exp_alerts:
          - exp_labels: {severity: critical, instance: failing}
            exp_annotations:
              summary: "the ingest's writer has failed to commit for a minute"
              description: "The database refuses writes (disk full, --max-db-bytes reached, I/O error); the ingest retries and holds the samples, /readyz answers 503 and says why."
      - eval_time: 4m
        alertname: FleetDatabaseDiskNearlyFull
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetDatabaseDiskNearlyFull
        exp_alerts:
          - exp_labels: {severity: warning, instance: edge}
            exp_annotations:
              summary: "the database's disk has 9% left"
              description: "Shorten --retain-raw, move the database to a larger disk, or add space before the writer fails."
          - exp_labels: {severity: warning, instance: full}
            exp_annotations:
              summary: "the database's disk has 5% left"
              description: "Shorten --retain-raw, move the database to a larger disk, or add space before the writer fails."
      - eval_time: 30m
        alertname: FleetDatabaseDiskFillsWithinADay
        exp_alerts: []
      - eval_time: 31m
        alertname: FleetDatabaseDiskFillsWithinADay
        exp_alerts:
          - exp_labels: {severity: warning, instance: filling}
            exp_annotations:
              summary: "at the last six hours' pace the database's disk is full within a day"
      - eval_time: 4m
        alertname: FleetDatabaseNearItsLimit
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetDatabaseNearItsLimit
        exp_alerts:
          - exp_labels: {severity: warning, instance: at-limit}
            exp_annotations:
              summary: "the database is at 95% of --max-db-bytes"
              description: "Past the limit the ingest waits and /readyz answers 503."
          - exp_labels: {severity: warning, instance: edge}
            exp_annotations:
              summary: "the database is at 92% of --max-db-bytes"
              description: "Past the limit the ingest waits and /readyz answers 503."
      - eval_time: 1m
        alertname: FleetCertificateExpiresSoon
        exp_alerts:
          - exp_labels: {severity: warning, certificate: listen_certificate}
            exp_annotations:
              summary: "the server's listen_certificate expires in 11d 13h 45m 40s"
              description: "Renew it with `fleet-server pki` before it expires: robots and routers refuse an expired certificate and the fleet goes silent."
          - exp_labels: {severity: warning, certificate: root_ca_certificate, instance: fortnight}
            exp_annotations:
              summary: "the server's root_ca_certificate expires in 14d 23h 59m 0s"
              description: "Renew it with `fleet-server pki` before it expires: robots and routers refuse an expired certificate and the fleet goes silent."
      - eval_time: 1m
        alertname: FleetCertificateExpiresInDays
        exp_alerts:
          - exp_labels: {severity: critical, certificate: root_ca_certificate, instance: near}
            exp_annotations:
              summary: "the server's root_ca_certificate expires in 2d 11h 59m 0s"
          - exp_labels: {severity: critical, certificate: root_ca_certificate, instance: old}
            exp_annotations:
              summary: "the server's root_ca_certificate expires in 1d 3h 45m 40s"

  - name: certificates far from expiry
    interval: 1m
    input_series:
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="listen_certificate"}'
        values: '8640000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate"}'
        values: '1900000x10'
    alert_rule_test:
      - eval_time: 1m
        alertname: FleetCertificateExpiresSoon
        exp_alerts: []
      - eval_time: 1m
        alertname: FleetCertificateExpiresInDays
        exp_alerts: []
