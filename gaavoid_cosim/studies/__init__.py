"""Studies: the computations behind the reports, returning data and writing nothing.

Each module here runs one study (the paper's tables, the plant comparison, the
control analysis, the fidelity study) from the layers below it and returns
frozen dataclasses of numbers; :mod:`gaavoid_cosim.reports` turns those into
documents.  A study never formats text for a document and never writes a file.
"""
