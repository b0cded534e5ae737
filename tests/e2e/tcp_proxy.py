"""The TCP relay the e2e tests cut and restore (it lives in `sim.tcp_proxy`, for `usvd bench
chaos` too)."""

from sim.tcp_proxy import TcpProxy

__all__ = ["TcpProxy"]
