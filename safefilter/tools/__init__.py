"""Tools around the filters: closed-loop simulation, the true optimum, the study,
identification from logs and bags, and figures. Nothing in a control loop imports them."""
