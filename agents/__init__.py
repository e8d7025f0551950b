"""Everything that decides: the Agent protocol, batched team policies, networks, heuristics,
the team spec (`agents.team_spec`) and the one builder from it to the parts (`agents.team`).

Imports only the world layer (`marl_uav.sim`, `marl_uav.config`, `marl_uav.schema`,
`marl_uav.envs`).
"""

from agents.base import Agent, ComposedTeam, ExpertPart, HeadingPart, RouterPart, TeamPolicy

__all__ = ["Agent", "ComposedTeam", "ExpertPart", "HeadingPart", "RouterPart", "TeamPolicy"]
