"""The one exception type of manipcal."""


class CalibrationError(ValueError):
    """Bad input or an impossible request.

    The message names what is wrong and where: file, row (1-based, as a spreadsheet counts
    data rows after the header), column and what was expected.
    """
