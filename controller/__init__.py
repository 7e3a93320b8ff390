"""The paper's mathematics: basis, adaptive law eq. (16)-(18), theta* design, robustness figures."""
