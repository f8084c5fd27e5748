"""The 1995 paper's robot and study: MultiCraft's constants and parameter groups, the section 5 study.

Nothing in the generic modules imports this subpackage; it builds on them.
"""
