"""The options of ``lidarodom replay`` as a pydantic model (each description is its command-line help)."""

from __future__ import annotations

from pydantic import BaseModel, Field

__all__ = ["ReplayOptions"]


class ReplayOptions(BaseModel):
    """Where ``lidarodom replay`` sends a pcap's datagrams, how fast, and which of them."""

    port: int = Field(2368, ge=1, le=65535, description="Destination UDP port.")
    host: str = Field("127.0.0.1", description="Destination address (loopback by default).")
    rate: float = Field(1.0, description="Speed-up of the recorded timing; 0 = as fast as possible.")
    loop: bool = Field(False, description="Start over at the end until interrupted.")
    source_port: int = Field(
        2368,
        ge=-1,
        le=65535,
        description="Replay the recorded datagrams to this port (Velodyne data: 2368); -1 = every UDP datagram.",
    )
