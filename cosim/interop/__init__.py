"""Other tools' formats: SSP 1.0 export (ssp.py). Nothing is imported here."""
