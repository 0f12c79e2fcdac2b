"""The companion's application layer: the flight loop, logging, console, reports and the CLI."""
