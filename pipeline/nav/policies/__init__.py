"""Navigation policies (backends) behind one interface: ``openai``, ``grounded``, reply cache."""

from pipeline.nav.policies.base import Decision, Policy, add_usage, empty_usage

__all__ = ["Decision", "Policy", "add_usage", "empty_usage"]
