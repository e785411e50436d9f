"""Group pictures: re-shade subjects with a scene's light, lay them out, render, composite."""
from .group import (GroupLayout, GroupPicture, Placement, Subject, auto_layout, compose, contact_shadows,
                    load_subject, parse_layout, write_group)
from .make import make_group_picture

__all__ = ["GroupLayout", "GroupPicture", "Placement", "Subject", "auto_layout", "compose", "contact_shadows",
           "load_subject", "make_group_picture", "parse_layout", "write_group"]
