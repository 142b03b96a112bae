"""What a loopback host is, for the server (who may read without a token, :mod:`.deps`) and
for the client (where a token may go over plain http, and which requests skip the
environment's proxies, :mod:`.client`)."""

from __future__ import annotations

import ipaddress


def is_loopback(host: str) -> bool:
    """``host`` (a name, or an address; IPv6 with or without brackets) is this machine's
    loopback interface: ``localhost``, 127.0.0.0/8 or ``::1``."""
    name = host.strip().strip("[]").rstrip(".").lower()
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False
