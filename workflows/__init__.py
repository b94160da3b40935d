"""Workflows: compose tasks (RVE study cases, slope load steps), hand them to an engine."""
