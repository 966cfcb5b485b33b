"""Importing this module registers every robot (spec + ManiSkill agent)."""
