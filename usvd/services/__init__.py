"""The daemon's services, one job each: the input pipeline (`inputs`), the planner (`planner`),
the autopilot commands the behaviours ask for (`commands`), the failsafe watch (`watch`), what
is published when (`telemetry`) and the shore's verbs and queries (`shore`)."""
