"""Campaigns: station lists from the files people bring (`files`, read on the shore side, so
the boat needs no GIS stack), the distance matrix over water and the order (`ordering`, numpy,
numba and OR-tools), and the boat's queue as an ordering problem (`queue`). None of it knows
Zenoh or MAVLink; the daemon's `usvd.services.ordering` runs it in an executor."""
