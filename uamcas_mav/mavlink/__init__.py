"""MAVLink at the wire: endpoint URLs, a per-datagram codec over pymavlink, asyncio UDP links."""
