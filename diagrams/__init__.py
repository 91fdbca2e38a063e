"""Builders that wire MultibodyPlants (FANUC arms, tools, objects, contact) and the skills into Diagrams."""
