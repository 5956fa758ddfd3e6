"""TacTip camera driver, MCAP recording and replay (see docs/tactip_driver.md)."""
