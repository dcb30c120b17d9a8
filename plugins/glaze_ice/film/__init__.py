"""The surface film (``film/lubrication``, docs/film.md): water thinner than a particle carried on the surface
elements, its heat balance per element, and the dense ice it grows."""

from .fields import FILM_FIELDS
from .stage import FilmStage

__all__ = ["FILM_FIELDS", "FilmStage"]
