"""Campaigns: station lists from the files people bring (`files`, read on the shore side, so
the boat needs no GIS stack) and the order the boat visits them in (`ordering`, pure numpy and
OR-tools: it knows nothing of Zenoh or MAVLink)."""
