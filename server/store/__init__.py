"""The route database (SQLite, WAL) at ``<routes_db>/retrace.sqlite``."""

from __future__ import annotations

from server.store.db import DB_FILENAME as DB_FILENAME
from server.store.db import SCHEMA_VERSION as SCHEMA_VERSION
from server.store.db import ExperienceEntry as ExperienceEntry
from server.store.db import ExperienceRecord as ExperienceRecord
from server.store.db import RecordNotFound as RecordNotFound
from server.store.db import ReferenceEntry as ReferenceEntry
from server.store.db import ReferenceSetRecord as ReferenceSetRecord
from server.store.db import RouteDeletion as RouteDeletion
from server.store.db import RouteRecord as RouteRecord
from server.store.db import RouteStore as RouteStore
from server.store.db import RunRecord as RunRecord
from server.store.db import RunSample as RunSample
from server.store.db import StoreError as StoreError
from server.store.db import TeachFrame as TeachFrame
from server.store.db import TeachFrames as TeachFrames
