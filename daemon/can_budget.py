"""The name config/BUS_BUDGET.md first gave the bus budget: see gaitsync.bus.budget."""
from gaitsync.bus.budget import *
from gaitsync.bus.budget import __all__  # noqa: F401
