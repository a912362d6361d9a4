"""Transports that only move bytes: the CAN bridge (python-can, imported there only), the
socket server (TCP, UDP, JSON lines) and its connections, the clients and the announcement
listener."""
