"""An Optuna study's SQLite storage, opened so that two processes may open one new file at once.

Two processes opening a fresh SQLite file (a sweep starting while `pursuit-sweep` or a script reads
its folder) both run Optuna's schema migration, and the slower one fails on the version row the
other just wrote (sqlite3.IntegrityError), or on the file's lock (OperationalError). Optuna does
not retry that; the second try finds the tables made and only reads them. The sweeper
(`hydra/sweeper=pursuit_optuna`) and the reader (`pursuit-sweep`) both open their storage here.
"""

from __future__ import annotations

import time


def open_storage(url: str, attempts: int = 20):
    """``optuna.storages.RDBStorage(url)``, tried up to ``attempts`` times (0.1 s, 0.2 s, ... apart)
    while it meets a creation race; the last try raises what it meets."""
    import optuna  # the optional 'sweep' extra
    from sqlalchemy.exc import IntegrityError, OperationalError  # the optional 'sweep' extra

    for attempt in range(attempts - 1):
        try:
            return optuna.storages.RDBStorage(url)
        except (IntegrityError, OperationalError):
            time.sleep(0.1 * (attempt + 1))
    return optuna.storages.RDBStorage(url)
