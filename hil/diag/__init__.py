"""Diagnostics: UDS on ISO-TP. The description (description.py), the brake ECU's DTC memory
(dtc.py) and server (server.py), the ISO-TP link a node serves it on (link.py), the tester (client.py)."""
