"""singularity-osc: operational space control through kinematic singularities.

An implementation, on Drake, of Chong, Jorda and Khatib, "Robust Singularity
Handling in Operational Space Control". Sub-packages:

- ``singularity_osc.core``: the mathematics, as plain functions on arrays;
- ``singularity_osc.models``: our Franka Panda and PUMA 560 models and the
  function that adds one to a ``MultibodyPlant``;
- ``singularity_osc.systems``: the pydrake ``LeafSystem`` s;
- ``singularity_osc.diagrams``: builders that wire them into ``Diagram`` s.
"""

__version__ = "0.1.0"
