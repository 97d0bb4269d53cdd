"""Built-in descriptor methods (imported as ``vprbench.methods``), one module or sub-package each."""
