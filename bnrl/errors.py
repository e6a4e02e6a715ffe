"""Exceptions raised at bnrl's boundaries.

Every error names the problem and the fix. Callers catch :class:`BnrlError` to handle any of them; the CLI
prints ``str(err)`` on one line and exits non-zero.
"""

from __future__ import annotations


class BnrlError(Exception):
    """Base class of every error bnrl raises on purpose."""


# --- data -------------------------------------------------------------------------------------------------
class DataError(BnrlError, ValueError):
    """A user's table cannot be used as it is."""


class EmptyDataError(DataError):
    """The file or frame has no rows or no columns."""


class FileFormatError(DataError):
    """The file cannot be read: unknown extension, or its contents do not parse."""


class DuplicateColumnError(DataError):
    """Two or more columns share a name."""


class NonNumericColumnError(DataError):
    """A column holds values that are not numbers."""


class MissingValueError(DataError):
    """A cell holds NaN or +-inf."""


class ConstantColumnError(DataError):
    """A column has a single distinct value, so it carries no information."""


class TooFewRowsError(DataError):
    """The table has fewer rows than columns."""


class MixedTypeColumnError(DataError):
    """A column mixes kinds of values (numbers and text), or a table mixes discrete and continuous columns."""


class TooManyStatesError(DataError):
    """A discrete column has more distinct states than allowed (``max_states``)."""


# --- graphs -----------------------------------------------------------------------------------------------
class GraphError(BnrlError, ValueError):
    """A graph cannot be used as it is."""


class CyclicGraphError(GraphError):
    """A graph that must be a DAG has a directed cycle."""


class NodeMismatchError(GraphError):
    """Two graphs, or a graph and a table, do not name the same variables."""


# --- models and queries -----------------------------------------------------------------------------------
class ModelError(BnrlError, ValueError):
    """A probabilistic model is malformed or cannot be read."""


class QueryError(BnrlError, ValueError):
    """A query names unknown variables or states, or conditions on impossible evidence."""


# --- configuration ----------------------------------------------------------------------------------------
class ConfigError(BnrlError, ValueError):
    """An option or hyperparameter is out of range."""


class CheckpointError(ConfigError):
    """A checkpoint file is truncated, corrupt or not a checkpoint; it is left untouched."""


class LayoutMismatchError(ConfigError):
    """A trained network is asked to read observations laid out otherwise than those it was trained on
    (agent-level vs entity tokens, or another task's layout)."""


# --- warnings ---------------------------------------------------------------------------------------------
class BnrlWarning(UserWarning):
    """Base class of the warnings bnrl gives; the CLI prints each as one ``warning: ...`` line."""


class OneStateColumnWarning(BnrlWarning):
    """A discrete column holds a single state; it is kept as a node with a one-state CPT."""
