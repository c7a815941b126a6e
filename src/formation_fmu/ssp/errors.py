"""The one exception of the SSP package."""
from ..errors import InputError


class SSPError(InputError):
    """An SSP file, folder or archive that cannot be read or does not fit its FMUs.

    The message names the file, the element (with its line when known) and the
    offending name or value, so it can be shown to a user as is.

    Attributes
    ----------
    file : str or None
        The file (an .ssp, .ssd, .ssv, .fmu or folder) the problem is in.
    line : int or None
        Line of the offending element in that file, when known.
    """

    def __init__(self, message, file=None, line=None):
        where = ""
        if file is not None:
            where = str(file) + (f":{line}" if line else "") + ": "
        super().__init__(where + message)
        self.file = None if file is None else str(file)
        self.line = line
        self.problem = message
