"""Typed configuration: the schema (config.schema) and its only loader (config.load)."""
