# Unit tests of alerts.yml, each alert fired and not: `promtool test rules alerts_test.yml`
# (Debian's prometheus package; .ci/packages runs it). Series are synthetic; a unit test's clock
# starts at Unix time 0, so a timestamp series near 0 is "now".
rule_files:
  - alerts.yml
evaluation_interval: 1m
tests:
  - name: robots
    interval: 1m
    input_series:
      # silent stopped at time 0; live's newest sample is always the last minute's.
      - series: 'fleet_robot_last_sample_timestamp_seconds{robot="silent"}'
        values: '0x20'
      - series: 'fleet_robot_last_sample_timestamp_seconds{robot="live"}'
        values: '0+60x20'
      # stuck holds fallback; flapping never for two minutes in a row.
      - series: 'fleet_robot_fallback{robot="stuck"}'
        values: '0 0 1 1 1 1 1 1 1 1'
      - series: 'fleet_robot_fallback{robot="flapping"}'
        values: '1 0 1 0 1 0 1 0 1 0'
      - series: 'fleet_throughput_ratio{robot="lossy"}'
        values: '0.5x10'
      - series: 'fleet_throughput_ratio{robot="fine"}'
        values: '1x10'
      - series: 'fleet_throughput_ratio{robot="dips"}'
        values: '0.98 1 0.98 1 0.98 1 0.98 1 0.98 1 0.98'
      - series: 'fleet_config_drift_fields{robot="drifted"}'
        values: '2x20'
      - series: 'fleet_config_drift_fields{robot="in-force"}'
        values: '0x20'
    alert_rule_test:
      - eval_time: 5m
        alertname: FleetRobotOffline
        exp_alerts: []
      - eval_time: 10m
        alertname: FleetRobotOffline
        exp_alerts:
          - exp_labels: {severity: warning, robot: silent}
            exp_annotations:
              summary: "robot silent has sent nothing for 10m 0s"
              description: "Its newest sample is more than five minutes old: the robot is off, out of reach, or its agent stopped. The fleet page shows when it was last seen."
      - eval_time: 3m
        alertname: FleetRobotInSafetyFallback
        exp_alerts: []
      - eval_time: 6m
        alertname: FleetRobotInSafetyFallback
        exp_alerts:
          - exp_labels: {severity: warning, robot: stuck}
            exp_annotations:
              summary: "robot stuck has been in safety fallback for two minutes"
              description: "The agent lost its motor or vision signal (or a sensor reads nonsense) and holds the safe frequency and speed. Its events on the robot page say why."
      - eval_time: 4m
        alertname: FleetRobotLosingEvents
        exp_alerts: []
      - eval_time: 8m
        alertname: FleetRobotLosingEvents
        exp_alerts:
          - exp_labels: {severity: warning, robot: lossy}
            exp_annotations:
              summary: "robot lossy has processed 50% of its camera events for five minutes"
              description: "The vision app drops events: the CPU frequency is too low for the speed and scene. The controller should have retuned; check its thresholds and the robot's surface."
      - eval_time: 10m
        alertname: FleetConfigDriftNotResolving
        exp_alerts: []
      - eval_time: 16m
        alertname: FleetConfigDriftNotResolving
        exp_alerts:
          - exp_labels: {severity: warning, robot: drifted}
            exp_annotations:
              summary: "robot drifted has run 2 value(s) other than its desired configuration for 15 minutes"
              description: "The server pushes the desired configuration to a drifted robot again and again; one that stays drifted refuses it or does not answer. Its configuration history says which."

  - name: energy per metre against the robot's own week
    # Every 15 minutes each robot drives 25 m. heavy spent 10 J/m for a week, then 20 J/m for its
    # last 25 hours; steady spends 10 J/m throughout; parked spent like heavy but stopped driving.
    interval: 15m
    input_series:
      - series: 'fleet_distance_metres_total{robot="heavy"}'
        values: '0+25x800'
      - series: 'fleet_energy_joules_total{robot="heavy"}'
        values: '0+250x700 175500+500x99'
      - series: 'fleet_distance_metres_total{robot="steady"}'
        values: '0+25x800'
      - series: 'fleet_energy_joules_total{robot="steady"}'
        values: '0+250x800'
      - series: 'fleet_distance_metres_total{robot="parked"}'
        values: '0+25x700 17500x99'
      - series: 'fleet_energy_joules_total{robot="parked"}'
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

  - name: server
    interval: 1m
    input_series:
      - series: 'fleet_ingest_rejected_messages_total{robot="(unattributed)"}'
        values: '0+10x30'
      - series: 'fleet_ingest_rejected_messages_total{robot="quiet"}'
        values: '5x30'
      # One message set aside at 5 min, none after.
      - series: 'fleet_ingest_set_aside_total'
        values: '0x4 1x25'
      - series: 'fleet_ingest_writer_failing{instance="failing"}'
        values: '0 0 1 1 1 1 1 1'
      - series: 'fleet_ingest_writer_failing{instance="recovering"}'
        values: '1 0 1 0 1 0 1 0'
      - series: 'fleet_database_disk_available_bytes{instance="full"}'
        values: '5x10'
      - series: 'fleet_database_disk_size_bytes{instance="full"}'
        values: '100x10'
      - series: 'fleet_database_disk_available_bytes{instance="roomy"}'
        values: '50x10'
      - series: 'fleet_database_disk_size_bytes{instance="roomy"}'
        values: '100x10'
      - series: 'fleet_database_disk_available_bytes{instance="filling"}'
        values: '1000000000-1000000x120'
      - series: 'fleet_database_disk_size_bytes{instance="filling"}'
        values: '2000000000x120'
      - series: 'fleet_database_disk_available_bytes{instance="slow"}'
        values: '1000000000-1000x120'
      - series: 'fleet_database_disk_size_bytes{instance="slow"}'
        values: '2000000000x120'
      - series: 'fleet_database_size_bytes{instance="at-limit"}'
        values: '95x10'
      - series: 'fleet_database_max_bytes{instance="at-limit"}'
        values: '100x10'
      - series: 'fleet_database_size_bytes{instance="below"}'
        values: '50x10'
      - series: 'fleet_database_max_bytes{instance="below"}'
        values: '100x10'
      # Expiring in about 11.6 days, in 1.2 days, and in 100 days (the clock starts at 0).
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="listen_certificate"}'
        values: '1000000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="old"}'
        values: '100000x10'
      - series: 'fleet_certificate_expiry_timestamp_seconds{certificate="root_ca_certificate", instance="new"}'
        values: '8640000x10'
    alert_rule_test:
      - eval_time: 5m
        alertname: FleetIngestRefusingMessages
        exp_alerts: []
      - eval_time: 15m
        alertname: FleetIngestRefusingMessages
        exp_alerts:
          - exp_labels: {severity: warning, robot: "(unattributed)"}
            exp_annotations:
              summary: "the ingest has refused messages of (unattributed) for ten minutes"
              description: "Malformed, implausible, mis-addressed or over-quota messages (robot=\"(unattributed)\": keys that name no robot the server knows). /readyz lists the latest refusals."
      - eval_time: 4m
        alertname: FleetIngestSettingAside
        exp_alerts: []
      - eval_time: 7m
        alertname: FleetIngestSettingAside
        exp_alerts:
          - exp_labels: {severity: warning}
            exp_annotations:
              summary: "the ingest set 1 message(s) aside in 15 minutes"
              description: "Messages that could not be stored as they are were kept whole in the set-aside table; nothing is lost, but reports leave them out until an operator takes them back."
      - eval_time: 25m
        alertname: FleetIngestSettingAside
        exp_alerts: []
      - eval_time: 2m
        alertname: FleetIngestWriterFailing
        exp_alerts: []
      - eval_time: 5m
        alertname: FleetIngestWriterFailing
        exp_alerts:
          - exp_labels: {severity: critical, instance: failing}
            exp_annotations:
              summary: "the ingest's writer has failed to commit for a minute"
              description: "The database refuses writes (disk full, --max-db-bytes reached, I/O error); the ingest retries and holds the samples, /readyz answers 503 and says why."
      - eval_time: 3m
        alertname: FleetDatabaseDiskNearlyFull
        exp_alerts: []
      - eval_time: 8m
        alertname: FleetDatabaseDiskNearlyFull
        exp_alerts:
          - exp_labels: {severity: warning, instance: full}
            exp_annotations:
              summary: "the database's disk has 5% left"
              description: "Shorten --retain-raw, move the database to a larger disk, or add space before the writer fails."
      - eval_time: 20m
        alertname: FleetDatabaseDiskFillsWithinADay
        exp_alerts: []
      - eval_time: 60m
        alertname: FleetDatabaseDiskFillsWithinADay
        exp_alerts:
          - exp_labels: {severity: warning, instance: filling}
            exp_annotations:
              summary: "at the last six hours' pace the database's disk is full within a day"
      - eval_time: 3m
        alertname: FleetDatabaseNearItsLimit
        exp_alerts: []
      - eval_time: 8m
        alertname: FleetDatabaseNearItsLimit
        exp_alerts:
          - exp_labels: {severity: warning, instance: at-limit}
            exp_annotations:
              summary: "the database is at 95% of --max-db-bytes"
              description: "Past the limit the ingest waits and /readyz answers 503."
      - eval_time: 1m
        alertname: FleetCertificateExpiresSoon
        exp_alerts:
          - exp_labels: {severity: warning, certificate: listen_certificate}
            exp_annotations:
              summary: "the server's listen_certificate expires in 11d 13h 45m 40s"
              description: "Renew it with `fleet-server pki` before it expires: robots and routers refuse an expired certificate and the fleet goes silent."
          - exp_labels: {severity: warning, certificate: root_ca_certificate, instance: old}
            exp_annotations:
              summary: "the server's root_ca_certificate expires in 1d 3h 45m 40s"
              description: "Renew it with `fleet-server pki` before it expires: robots and routers refuse an expired certificate and the fleet goes silent."
      - eval_time: 1m
        alertname: FleetCertificateExpiresInDays
        exp_alerts:
          - exp_labels: {severity: critical, certificate: root_ca_certificate, instance: old}
            exp_annotations:
              summary: "the server's root_ca_certificate expires in 1d 3h 45m 40s"
