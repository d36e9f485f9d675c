"""Builders that wire the systems and a plant into Drake ``Diagram`` s."""
