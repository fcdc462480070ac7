"use strict";
async function refreshStatus() {
  try {
    const response = await fetch("api/status");
    const status = await response.json();
    document.getElementById("status-hardware").textContent = status.hardware;
    document.getElementById("status-mode").textContent = status.mode;
    document.getElementById("status-version").textContent = status.version;
    document.getElementById("status-stop").textContent = status.last_stop_reason || "none";
    document.getElementById("status-message").textContent = "Connected.";
  } catch (error) {
    document.getElementById("status-message").textContent = "Console unreachable: " + error;
  }
}
refreshStatus();
setInterval(refreshStatus, 1000);
