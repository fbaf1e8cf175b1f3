"""Shared by the test FMUs: what PythonFMU's model description leaves out."""


def add_initial_unknowns(root):
    """List every output as an initial unknown, as FMI 2.0 asks of calculated outputs."""
    structure = root.find("ModelStructure")
    initial = structure.makeelement("InitialUnknowns", {})
    for unknown in structure.find("Outputs"):
        initial.append(unknown.makeelement("Unknown", {"index": unknown.get("index")}))
    structure.append(initial)
    return root
