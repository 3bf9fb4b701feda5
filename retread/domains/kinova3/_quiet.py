"""Keep robosuite quiet. Must be imported before robosuite is.

Robosuite's logger prints INFO/WARNING lines at import (missing private macro
file, optional robosuite_models / mink) and when controllers load. Its
``DefaultLogger`` sets the level and adds a console handler itself, so a level
set beforehand would be overwritten; a filter on the logger survives that.
"""

from __future__ import annotations

import logging

ROBOSUITE_LOGGER = "robosuite_logs"


class _BelowError(logging.Filter):
    name = "retread-quiet"

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def quiet_robosuite() -> None:
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    if not any(isinstance(f, _BelowError) for f in logger.filters):
        logger.addFilter(_BelowError())


quiet_robosuite()
