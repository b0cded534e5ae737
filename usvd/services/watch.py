"""The failsafe watch: what must be seen every so often (a GPS fix, shore contact), the
autopilot link coming and going, and the autopilot changing its mode by itself. It only
detects; what each failsafe does is the helm's (`usvd.mission.decisions`)."""

from __future__ import annotations

import time

from usvd.autopilot import AutopilotLink
from usvd.bus import ShoreBus
from usvd.config import FailsafeConfig
from usvd.control.failsafe import Outage
from usvd.control.takeover import ModeWatch, warnings_since
from usvd.mission.helm import Helm


class FailsafeWatch:
    """GPS (`gps`, fed by the input pipeline) and shore (`shore`) outages, link and mode
    changes, reported to the helm. `bus` is None until the shore link is up."""

    def __init__(self, cfg: FailsafeConfig, link: AutopilotLink, helm: Helm, gps: Outage) -> None:
        self.cfg, self.link, self.helm, self.gps = cfg, link, helm, gps
        self.shore = Outage(cfg.shore_link_timeout_s)
        self.modes = ModeWatch()
        self.bus: ShoreBus | None = None
        self._first_link = True

    def on_link(self, up: bool) -> None:
        """The autopilot's heartbeat lost or back (from `AutopilotLink.on_link`)."""
        helm = self.helm
        if not up:
            action = self.cfg.on_autopilot_link_loss
            helm.event("autopilot_link", f"autopilot heartbeat lost: {action}", severity="warning")
            helm.failsafe("autopilot_link", action, "autopilot link lost")
            return
        helm.event("autopilot_link", "autopilot heartbeat back")
        first, self._first_link = self._first_link, False
        if first and self.link.armed and self.link.mode == "GUIDED":
            # still driving to a target of a previous run (a crash and restart): keep station
            # until the pose, the map and the plan are ours again
            helm.autopilot.mode("LOITER", "stop a previous run's drive")
        helm.autopilot.link_back()
        helm.failsafe_cleared("autopilot_link", "autopilot link back")

    def check(self) -> None:
        """GPS fix and shore contact timeouts (`[failsafe]`), the autopilot's mode; once per
        tick."""
        f, helm = self.cfg, self.helm
        if self.link.connected:
            change = self.gps.check(helm.now())
            if change == "lost":
                helm.failsafe("gps", f.on_gps_lost, f"no GPS fix for {f.gps_lost_timeout_s:g} s")
            elif change == "back":
                helm.failsafe_cleared("gps", "GPS fix back")
        if self.bus is not None:
            t = time.monotonic()
            if self.bus.shore_present:
                self.shore.seen(t)
            change = self.shore.check(t)
            if change == "lost":
                why = f"no shore contact for {f.shore_link_timeout_s:g} s"
                helm.failsafe("shore_link", f.on_shore_link_loss, why)
            elif change == "back":
                helm.failsafe_cleared("shore_link", "shore contact back")
        self.check_mode()

    def check_mode(self) -> None:
        """The autopilot changing its mode by itself (`usvd.control.takeover`): say so; the
        helm stops driving. Its EKF having a position again clears an EKF failsafe's pause."""
        link, helm = self.link, self.helm
        requested_at = link.mode_requests.get(link.mode)
        change = self.modes.update(link.mode, requested_at, link.connected, time.monotonic())
        if change is None:
            if helm.paused_by == "autopilot_ekf" and link.ekf_ok:
                helm.failsafe_cleared("autopilot_ekf", "autopilot EKF has a position again")
            return
        previous, mode = change.previous, change.mode
        why = "; ".join(warnings_since(link.statustexts, change.since))
        helm.event(
            "autopilot_mode",
            f"autopilot switched itself {previous} -> {mode}" + (f" ({why})" if why else ""),
            severity="warning",
            previous=previous,
            mode=mode,
            ekf_position=link.ekf_ok,
        )
        if "fence" in why.lower():  # Rover's breach action (FENCE_ACTION): RTL or HOLD
            helm.event(
                "fence_breach",
                f"the boat left the autopilot's geofence; the autopilot switched to {mode}: "
                "resume once it is back inside (the route is planned inside the fence)",
                severity="warning",
                mode=mode,
            )
        helm.taken_over(mode, link.ekf_ok)
