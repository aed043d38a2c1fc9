"""Neural surrogate of the physics solver (PyTorch + Lightning).

    from surrogate import Surrogate, verify
    sur = Surrogate.load("runs/surrogate")
    sur.predict({"lube_nm": [1.0], "steepness": [1.1]}, tp_nm=[20.0])
    verify(sur, {"lube_nm": [1.0], "steepness": [1.1]})   # the solver checks the boundaries
"""

from surrogate.predict import OutOfDomainWarning, Surrogate
from surrogate.store import ModelFileError
from surrogate.verification import Verification, verify

__all__ = ["ModelFileError", "OutOfDomainWarning", "Surrogate", "Verification", "verify"]
