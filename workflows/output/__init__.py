"""The writers: results.h5, XDMF, report.md, run.json, derived fields, RVE drawings."""
