"""The bus: specs and transports, private network namespaces, the DBC, codec, E2E protection, the
mapping of named values onto signals, what `hil check` judges (health) and the load formulas."""
