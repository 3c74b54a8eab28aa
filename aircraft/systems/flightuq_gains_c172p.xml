<?xml version="1.0"?>
<!-- flightuq autopilot gains for the stock JSBSim Cessna 172P (see flightuq_autopilot.xml for the loops). -->
<system name="flightuq gains c172p">
  <property value="2.5">flightuq/gain/heading-to-bank</property>   <!-- rad bank per rad heading error -->
  <property value="0.2">flightuq/gain/heading-ki</property>        <!-- rad bank per rad s of heading error -->
  <property value="0.005">flightuq/gain/heading-integrate-within-rad</property> <!-- 0.3 deg -->
  <property value="2.0">flightuq/gain/roll-kp</property>           <!-- aileron per rad bank error -->
  <property value="0.2">flightuq/gain/roll-ki</property>
  <property value="0.3">flightuq/gain/roll-kd</property>           <!-- aileron per rad/s roll rate -->
  <property value="-2.0">flightuq/gain/yaw-kbeta</property>         <!-- rudder per rad sideslip -->
  <property value="0.1">flightuq/gain/altitude-to-climb</property> <!-- ft/s climb per ft error -->
  <property value="10">flightuq/gain/climb-limit-fps</property>
  <property value="0.02">flightuq/gain/climb-kp</property>         <!-- elevator per ft/s climb error -->
  <property value="0.005">flightuq/gain/climb-ki</property>
  <property value="0.5">flightuq/gain/pitch-kq</property>          <!-- elevator per rad/s pitch rate -->
  <property value="0.0">flightuq/gain/turn-feedforward</property>
  <property value="0.05">flightuq/gain/airspeed-kp</property>      <!-- throttle per kt -->
  <property value="0.01">flightuq/gain/airspeed-ki</property>
</system>
