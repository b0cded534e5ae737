"""One campaign for several boats: the shore's fleet service (`usvd fleet serve`).

`allocate`: which boat samples which station (OR-tools, least makespan); `store`: the fleet's
SQLite state; `service`: the Zenoh side, leases and reassignment; `cli`: `usvd fleet`. The
boat's side of the lease is `usvd.mission.lease`.
"""
