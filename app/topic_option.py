"""`--topic ROLE=TOPIC`, shared by the studio and `evaluate`: which log topic plays which role."""

from __future__ import annotations

from prism_loc.errors import UserError
from prism_loc.replay.topics import ROLES


def named_topics(assignments: list[str]) -> dict[str, str]:
    """role -> topic from `--topic role=/name` strings; the roles and the topics are checked by the Session."""
    topics = {}
    for text in assignments:
        role, sep, topic = (part.strip() for part in text.partition("="))
        if not sep or not role or not topic:
            raise UserError(f"--topic {text!r}: expected ROLE=TOPIC with ROLE one of {', '.join(ROLES)}")
        if role not in ROLES:
            raise UserError(f"--topic {text!r}: unknown role {role}; expected one of {', '.join(ROLES)}")
        topics[role] = topic
    return topics
