"""The mathematics of the method, as plain functions on arrays (or on a plant
and its context): usable and testable without a Diagram."""
