"""The shore dashboard: `usvd shore serve`, a live web page for the fleet, bridged from Zenoh.

`state` keeps what each boat said (plain data), `bridge` feeds it from one Zenoh session and
asks the boats (map, task queue, samples, rpc verbs), `server` serves the page and its
WebSocket feed (aiohttp). The page itself is `static/` (plain canvas and DOM, no library).
"""
