<?xml version="1.0" encoding="UTF-8"?>
<additional xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/additional_file.xsd">
    <vType id="car" carFollowModel="IDM" accel="1.25" decel="2.09" emergencyDecel="9.0" apparentDecel="9.0" tau="1.2" minGap="3" delta="4" length="4" maxSpeed="27" speedFactor="1" speedDev="0" stepping="0.1" color="1,1,0"/>
</additional>
