"""The bus: specs and transports, private network namespaces, the DBC, codec, E2E protection and the
mapping of named values onto signals."""
